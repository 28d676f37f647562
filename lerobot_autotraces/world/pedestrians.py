"""Pedestrians moving by a social-force model (Helbing and Molnar 1995), numpy only.

Each person accelerates towards its goal at its preferred speed and is pushed away, exponentially in the
gap, by obstacles and by the others and the robot; for those the gap is taken where the pair will be
closest within the next second (collision prediction, as in Zanlungo et al. 2011), so people step aside
early instead of bumping. Interactions behind a person count less (anisotropy), and a slight turn of the
push to the right makes people facing each other pass on the right instead of stalling. Reaching its
goal, a person turns round and walks back.
"""

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .scenes import PedestrianSpec
from .shapes import ObstacleField


@dataclass(frozen=True)
class SocialForceParams:
    """Model constants (accelerations per unit mass)."""

    # Time to relax towards the preferred velocity (s).
    relaxation_s: float = 0.5
    # Push from another pedestrian at contact (m/s^2) ...
    agent_strength: float = 4.0
    # ... decaying with the gap over this length (m).
    agent_range: float = 0.4
    # Push from the robot at contact, which people give more room (m/s^2) ...
    robot_strength: float = 5.0
    # ... decaying over this length (m).
    robot_range: float = 0.6
    # Push from obstacles and walls at contact (m/s^2) ...
    obstacle_strength: float = 6.0
    # ... decaying over this length (m).
    obstacle_range: float = 0.2
    # Weight of interactions from straight behind (1 at the front).
    anisotropy: float = 0.35
    # People react to where the others will be closest within this time (s).
    anticipation_s: float = 1.0
    # Angle the push is turned to the person's right (radians), to break head-on symmetry.
    pass_right: float = 0.3
    # Speed cap as a multiple of the preferred speed.
    max_speed_factor: float = 1.3
    # Standard deviation of the random fluctuation (m/s^2).
    fluctuation: float = 0.1
    # A person this close to its goal turns back (m).
    goal_radius: float = 0.5
    # Interactions beyond this distance are ignored (m).
    cutoff: float = 4.0


# The arrays of a crowd that walking changes (the speeds and radii are the scene's).
CROWD_STATE = ("positions", "velocities", "headings", "origins", "goals")


class Crowd:
    """The pedestrians of one scene, stepped in time with the robot as one more agent to avoid."""

    def __init__(self, specs: Sequence[PedestrianSpec], params: SocialForceParams, seed: int) -> None:
        self.params = params
        self.rng = np.random.default_rng(seed)
        self.positions = np.array([s.position for s in specs], dtype=np.float64).reshape(-1, 2)
        self.origins = np.array([s.start for s in specs], dtype=np.float64).reshape(-1, 2)
        self.goals = np.array([s.goal for s in specs], dtype=np.float64).reshape(-1, 2)
        self.speeds = np.array([s.speed for s in specs], dtype=np.float64)
        self.radii = np.array([s.radius for s in specs], dtype=np.float64)
        direction = self.goals - self.positions
        direction /= np.maximum(np.linalg.norm(direction, axis=1, keepdims=True), 1e-9)
        self.velocities = direction * self.speeds[:, None]
        self.headings = np.arctan2(direction[:, 1], direction[:, 0])

    def __len__(self) -> int:
        return len(self.positions)

    def state(self) -> dict:
        """What changes as the crowd walks, as plain lists and ints (JSON keeps them exactly): positions,
        velocities, headings, the ends each person walks between, and the noise generator."""
        arrays = {name: getattr(self, name).tolist() for name in CROWD_STATE}
        return {**arrays, "rng": self.rng.bit_generator.state}

    def restore(self, state: dict) -> None:
        """Put the crowd back where `state()` found it (the same scene's crowd), noise stream included."""
        for name in CROWD_STATE:
            value = np.asarray(state[name], dtype=np.float64).reshape(getattr(self, name).shape)
            setattr(self, name, value)
        self.rng.bit_generator.state = state["rng"]

    def _push(
        self, offsets: np.ndarray, closing: np.ndarray, radii: np.ndarray, strength: float, decay: float
    ) -> np.ndarray:
        """Sum over sources of strength * exp(-gap / decay), with the gap and direction taken where each pair
        will be closest within the anticipation time (moving apart: where it is now), weighted by where the
        source lies relative to the person's heading.

        `offsets` (P, S, 2) point from the sources to the people, `closing` are the velocities of the people
        relative to the sources, `radii` (P, S) the sums of the body radii.
        """
        p = self.params
        speed2 = (closing**2).sum(-1)
        t = np.clip(-(offsets * closing).sum(-1) / np.maximum(speed2, 1e-9), 0.0, p.anticipation_s)
        ahead = offsets + t[..., None] * closing
        ahead_distance = np.linalg.norm(ahead, axis=-1)
        distance = np.linalg.norm(offsets, axis=-1)
        # A pair heading straight for each other meets at one point: push back along the line between them.
        direction = np.where((ahead_distance > 1e-3)[..., None], ahead, offsets)
        unit = direction / np.maximum(np.linalg.norm(direction, axis=-1), 1e-9)[..., None]
        heading = np.stack([np.cos(self.headings), np.sin(self.headings)], -1)[:, None, :]
        facing = -(offsets * heading).sum(-1) / np.maximum(distance, 1e-9)  # cosine: source ahead = 1
        weight = p.anisotropy + (1 - p.anisotropy) * (1 + facing) / 2
        gap = np.minimum(ahead_distance, distance) - radii
        magnitude = np.where(distance < p.cutoff, strength * np.exp(-gap / decay) * weight, 0.0)
        return (magnitude[..., None] * unit).sum(axis=1)

    def step(
        self,
        dt: float,
        obstacles: ObstacleField,
        robot_position: np.ndarray,
        robot_velocity: np.ndarray,
        robot_radius: float,
    ) -> None:
        """Advance every pedestrian by `dt` seconds (semi-implicit Euler)."""
        if len(self) == 0:
            return
        p = self.params
        to_goal = self.goals - self.positions
        arrived = np.linalg.norm(to_goal, axis=1) < p.goal_radius
        self.origins[arrived], self.goals[arrived] = self.goals[arrived].copy(), self.origins[arrived].copy()
        to_goal[arrived] = self.goals[arrived] - self.positions[arrived]
        desired = to_goal / np.maximum(np.linalg.norm(to_goal, axis=1, keepdims=True), 1e-9)
        force = (desired * self.speeds[:, None] - self.velocities) / p.relaxation_s

        offsets = self.positions[:, None, :] - self.positions[None, :, :]
        closing = self.velocities[:, None, :] - self.velocities[None, :, :]
        radii = self.radii[:, None] + self.radii[None, :]
        np.fill_diagonal(radii, -np.inf)  # no push from oneself
        push = self._push(offsets, closing, radii, p.agent_strength, p.agent_range)
        robot_offset = (self.positions - robot_position)[:, None, :]
        robot_closing = (self.velocities - robot_velocity)[:, None, :]
        robot_radii = (self.radii + robot_radius)[:, None]
        push += self._push(robot_offset, robot_closing, robot_radii, p.robot_strength, p.robot_range)
        cos, sin = (
            np.cos(p.pass_right),
            np.sin(p.pass_right),
        )  # counter-clockwise: a push from ahead turns right
        force += np.stack([cos * push[:, 0] - sin * push[:, 1], sin * push[:, 0] + cos * push[:, 1]], -1)

        if obstacles.count:
            distance, direction = obstacles.distances(self.positions)
            gap = distance - self.radii[:, None]
            magnitude = np.where(
                distance < p.cutoff, p.obstacle_strength * np.exp(-gap / p.obstacle_range), 0.0
            )
            force += (magnitude[..., None] * direction).sum(axis=1)
        force += self.rng.normal(0.0, p.fluctuation, force.shape)

        self.velocities += dt * force
        speed = np.linalg.norm(self.velocities, axis=1)
        cap = p.max_speed_factor * self.speeds
        self.velocities *= np.minimum(1.0, cap / np.maximum(speed, 1e-9))[:, None]
        self.positions += dt * self.velocities
        moving = speed > 0.1
        self.headings[moving] = np.arctan2(self.velocities[moving, 1], self.velocities[moving, 0])
