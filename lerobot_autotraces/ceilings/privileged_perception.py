"""What the simulator knows of one moment, as the privileged-perception ceiling reads it.

The same features come from a recording simulated again (fitting and open-loop evaluation) and from a live
`SocialNavEnv` (closed loop), so the ceiling drives on exactly what it was fitted on: the free distance
along `COLUMNS` rays across the camera's view and whether a person ends each, and the nearest people around
the robot (position and velocity in the robot's frame).
"""

from __future__ import annotations

import math

import numpy as np

from ..backbones.world_vision import COLUMNS, MAX_RANGE_M, free_space, visible_column_angles
from ..dataset_contract import IMAGE_SHAPE
from ..envs import SocialNavEnv
from ..world.scenes import Scene

# People described per frame, nearest first, each (present, x, y, vx, vy) in the robot's frame.
NEAREST_PEOPLE = 3
PERSON_FEATURES = 5
PERCEPTION_WIDTH = 2 * COLUMNS + NEAREST_PEOPLE * PERSON_FEATURES


def perception(
    scene: Scene,
    pose: np.ndarray,
    people: np.ndarray,
    velocities: np.ndarray,
    radii: np.ndarray,
    angles: np.ndarray,
) -> np.ndarray:
    """(PERCEPTION_WIDTH,) ray distances (/ MAX_RANGE_M) at `angles` from `pose` (x, y, yaw), whether a
    person ends each ray, and the nearest people within range (present, x, y, vx, vy; metres, m/s)."""
    distance, person = free_space(scene, pose, angles, people, radii)
    cos, sin = math.cos(pose[2]), math.sin(pose[2])
    to_robot = np.array([[cos, sin], [-sin, cos]])
    relative = (people - pose[:2]) @ to_robot.T
    nearby = np.zeros((NEAREST_PEOPLE, PERSON_FEATURES))
    order = np.argsort(np.linalg.norm(relative, axis=-1)) if len(people) else []
    for slot, k in enumerate(o for o in order if np.linalg.norm(relative[o]) < MAX_RANGE_M):
        if slot == NEAREST_PEOPLE:
            break
        nearby[slot] = [1.0, *relative[k], *(velocities[k] @ to_robot.T)]
    return np.concatenate([distance / MAX_RANGE_M, person.astype(float), nearby.ravel()]).astype(np.float32)


def env_perception(env: SocialNavEnv) -> np.ndarray:
    """`perception` of a live environment's current moment, through the columns of its camera."""
    truth = env.world_truth()
    angles = visible_column_angles(env.raw_format, env.robot, IMAGE_SHAPE[1])
    return perception(truth.scene, truth.pose, truth.people, truth.velocities, truth.radii, angles)
