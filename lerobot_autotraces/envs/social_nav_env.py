"""`SocialNavEnv`: the synthetic world as a closed-loop gymnasium environment in the dataset contract.

One episode is one seeded scene of a family (the seed fixes the layout, the pedestrians and their noise, so
the same seed gives bit-identical observations). Each `step` executes one commanded motion (dx, dy, dyaw)
over 1/fps s as the world's robot can (`motion.py`), integrating robot and social-force pedestrians, who
react to the robot, at the world's 0.05 s step. The episode ends on reaching the last of the scene's goals
in order (success; a goal on the way counts within the world's looser waypoint tolerance), on contact with
an obstacle, the walkable bounds or a person (terminated), or at the time limit (truncated).

Observations are the contract's: {"pixels": {"front": (H, W, 3) uint8}, "agent_pos": (2L+2,) float32},
which lerobot-eval turns into `observation.images.front` and `observation.state`. `info` carries
`is_success`, the running `social_metrics` and, at an episode's last step, its `episode_log`.

Every setting that sizes memory or time has a range (`ENV_SETTING_RANGES`), checked at construction; the
episode log grows with the episode (`_GrowingRows`), never with its time limit, so a long limit costs
nothing until an episode runs that long.
"""

import copy
import math
from dataclasses import dataclass
from typing import Any

import cv2
import gymnasium as gym
import numpy as np
from gymnasium import spaces

from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.world.pedestrians import Crowd
from lerobot_autotraces.world.planner import rollout
from lerobot_autotraces.world.scenes import FAMILIES, Scene, make_scene
from lerobot_autotraces.world.simulate import SimulationSettings, SimulationStart

from ..utils.setting_ranges import Range, check_ranges
from .expert import ExpertPlanner
from .motion import accelerate, arc_command
from .observation import ContractCamera, contract_state
from .route import GoalRoute
from .social_metrics import EpisodeLog, episode_metrics, person_gaps
from .top_down import TopDownView

# The converter's default task text, which policies trained on converted data saw.
TASK_DESCRIPTION = "Navigate to the goal."
# The range of each setting that sizes memory or time.
ENV_SETTING_RANGES: dict[str, Range] = {
    "fps": Range(1, 20, whole=True),
    "history_length": Range(1, 64, whole=True),
    "image_width": Range(8, 4096, whole=True),
    "image_height": Range(8, 4096, whole=True),
    "episode_time_s": Range(0.0, 3600.0, low_open=True),  # an episode of 0 s has no step
    "goal_horizon_s": Range(0.0, 3600.0),
    "route_speed_mps": Range(0.0, 10.0, low_open=True),  # a route speed of 0 puts the goal here
}
# World steps logged per chunk of the episode log (a 120 s episode at 20 Hz logs 2401).
LOG_CHUNK_ROWS = 1024


def check_env_settings(values: dict[str, Any], where: str = "") -> None:
    """Refuse, in one line naming it and its range, the first of `values`' ENV_SETTING_RANGES settings
    that is out of range, NaN, infinite or (for counts) not a whole number; `where` prefixes the name."""
    check_ranges(values, ENV_SETTING_RANGES, prefix=where)


@dataclass(frozen=True)
class WorldTruth:
    """The simulator's state at one moment, as a recording simulated again gives it."""

    scene: Scene
    # Robot pose (x, y, yaw) in the world frame.
    pose: np.ndarray
    # (P, 2) people's positions, their velocities over the last world step (m/s), and (P,) their radii.
    people: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray


class _GrowingRows:
    """An array of rows that grows with what is appended (by chunks, so appends stay cheap), not with the
    most it could ever hold."""

    def __init__(self, row_shape: tuple[int, ...]) -> None:
        self._data = np.zeros((0, *row_shape))
        self.size = 0

    def append(self, row: np.ndarray | float) -> None:
        if self.size == len(self._data):
            grown = np.zeros((max(LOG_CHUNK_ROWS, 2 * len(self._data)), *self._data.shape[1:]))
            grown[: self.size] = self._data[: self.size]
            self._data = grown
        self._data[self.size] = row
        self.size += 1

    @property
    def rows(self) -> np.ndarray:
        """The rows appended so far (a view)."""
        return self._data[: self.size]

    @property
    def allocated_bytes(self) -> int:
        return self._data.nbytes


class SocialNavEnv(gym.Env):
    """Drive to the scene's goals among pedestrians, seeing what a converted recording shows."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        family: str = "office",
        fps: int = 1,
        history_length: int = 8,
        image_size: tuple[int, int] = (160, 120),
        episode_time_s: float = 120.0,
        goal_horizon_s: float = 30.0,
        route_speed_mps: float = 1.1,
        raw_format: str = "scand",
        robot: str = "spot",
        render_mode: str = "rgb_array",
        simulation: SimulationSettings | None = None,
    ) -> None:
        """`image_size` is (width, height); `goal_horizon_s` x `route_speed_mps` is how far ahead along the
        route the state's goal lies (the expert's 30 s at its mean speed); `raw_format` and `robot` pick
        the camera of the recordings the policy was trained on (autotraces-world's SCAND Spot by default).
        Sizing settings out of `ENV_SETTING_RANGES` are refused (ValueError naming the setting and range)."""
        size = tuple(image_size)
        if len(size) != 2:
            raise ValueError(f"image_size must be (width, height), got {image_size!r}.")
        width, height = size
        check_env_settings(
            {
                "fps": fps,
                "history_length": history_length,
                "image_width": width,
                "image_height": height,
                "episode_time_s": episode_time_s,
                "goal_horizon_s": goal_horizon_s,
                "route_speed_mps": route_speed_mps,
            }
        )
        if family not in FAMILIES:
            raise ValueError(f"unknown scene family {family!r}; known: {', '.join(FAMILIES)}")
        self.settings = simulation or SimulationSettings()
        substeps = 1.0 / (fps * self.settings.dt_s)
        if fps <= 0 or abs(substeps - round(substeps)) > 1e-6:
            raise ValueError(f"fps={fps} must divide the world's {1 / self.settings.dt_s:g} Hz step rate")
        self.family, self.fps, self.history_length = family, fps, history_length
        self.image_size, self.raw_format, self.robot = tuple(image_size), raw_format, robot
        self.reach_m = goal_horizon_s * route_speed_mps
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": fps}
        self.task, self.task_description = family, TASK_DESCRIPTION
        self._substeps = round(substeps)
        # Read by lerobot-eval's rollout (as on gymnasium's TimeLimit wrapper).
        self._max_episode_steps = math.ceil(episode_time_s * fps - 1e-9)
        width, height = self.image_size
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Dict({"front": spaces.Box(0, 255, (height, width, 3), np.uint8)}),
                "agent_pos": spaces.Box(-np.inf, np.inf, (2 * history_length + 2,), np.float32),
            }
        )
        self.action_space = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self._scene: Scene | None = None
        self._expert: ExpertPlanner | None = None

    def reset(
        self, *, seed: int | None = None, options: dict | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """A new episode on the family's scene drawn from `seed` (without one: from the next seed of the
        last one's generator, so autoreset episodes are reproducible too), or on `options["scene"]` (e.g.
        an `autotraces-world` corpus's `episode_scene`)."""
        super().reset(seed=seed)
        scene = (options or {}).get("scene")
        if scene is None:
            scene = make_scene(self.family, seed if seed is not None else int(self.np_random.integers(2**31)))
        self._scene = scene
        self._expert = None
        s = self.settings
        self._camera = ContractCamera(scene, self.raw_format, self.robot, self.image_size)
        self._view = TopDownView(scene)
        self._route = GoalRoute(
            scene, s.limits.radius, s.planner, self.reach_m, s.goal_tolerance_m, s.waypoint_tolerance_m
        )
        self._crowd = Crowd(scene.pedestrians, s.crowd, seed=scene.seed)
        self._pose = np.asarray(scene.robot_start, dtype=np.float64)
        self._speed = self._turn = 0.0
        # Grown as the episode runs: a long time limit reserves nothing.
        self._robot = _GrowingRows((3,))
        self._people = _GrowingRows((len(self._crowd), 2))
        self._clearance = _GrowingRows(())
        self._record()
        self._step_poses = [self._pose.copy()]
        self._subgoals: list[np.ndarray] = []
        self._steps, self._timed_out = 0, False
        observation = self._observe()
        return observation, self._info(final=False)

    def step(self, action: np.ndarray) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        """Drive `action` = (dx, dy, dyaw), the motion to the next step in the robot's frame now."""
        if self._scene is None:
            raise RuntimeError("call reset() before step()")
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (3,) or not np.isfinite(action).all():
            raise ValueError(f"the action must be 3 finite numbers (dx, dy, dyaw), got {action.tolist()}")
        limits, dt = self.settings.limits, self.settings.dt_s
        target = arc_command(action, 1.0 / self.fps, limits)
        for _ in range(self._substeps):
            self._speed, self._turn = accelerate(self._speed, self._turn, target, limits, dt)
            speed, turn, pose = self._speed, self._turn, self._pose
            velocity = speed * np.array([math.cos(pose[2]), math.sin(pose[2])])
            self._crowd.step(dt, self._scene.obstacle_field, pose[:2], velocity, limits.radius)
            pose = rollout(pose, np.array([speed]), np.array([turn]), np.array([dt]))[0, 0]
            pose[2] = math.remainder(pose[2], 2 * math.pi)
            self._pose = pose
            self._record()
            if self._collided() or self._route.update(self._pose[:2]):
                break
        self._step_poses.append(self._pose.copy())
        self._steps += 1
        terminated = self._collided() or self._route.done
        self._timed_out = not terminated and self._steps >= self._max_episode_steps
        observation = self._observe()
        info = self._info(final=terminated or self._timed_out)
        reward = 1.0 if info["is_success"] else 0.0
        return observation, reward, terminated, self._timed_out, info

    def render(self) -> np.ndarray:
        """The top-down view beside the camera frame scaled to its height: (240, 640, 3) by default."""
        top = self._view(
            self._pose,
            self._robot.rows[:, :2],
            self._crowd.positions,
            self._crowd.radii,
            self.settings.limits.radius,
            self._route.reached,
            self._subgoals[-1],
            self._steps / self.fps,
        )
        height = top.shape[0]
        width = round(height * self._frame.shape[1] / self._frame.shape[0])
        camera = cv2.resize(self._frame, (width, height), interpolation=cv2.INTER_NEAREST)
        return np.concatenate([top, camera], axis=1)

    def expert_action(self) -> np.ndarray:
        """What the world's planner would command now (`expert.py`): the closed-loop upper bound."""
        if self._scene is None:
            raise RuntimeError("call reset() before expert_action()")
        if self._expert is None:
            self._expert = ExpertPlanner(self._scene, self.settings)
        crowd = self._crowd
        return self._expert.action(
            self._pose,
            self._speed,
            self._turn,
            self._route.reached,
            crowd.positions,
            crowd.velocities,
            crowd.radii,
            1.0 / self.fps,
        )

    def expert_future(self, horizon: int) -> np.ndarray | None:
        """(horizon, 2) waypoints, in the robot's frame now, that the world's planner would drive over the
        next `horizon` steps from this very state (people reacting as they would): the expert's label for a
        state a policy led the robot into (DAgger). Run on a copy, so this episode goes on untouched; None
        when the expert's drive ends first (goal reached, contact or time limit)."""
        if self._scene is None:
            raise RuntimeError("call reset() before expert_future()")
        twin = copy.deepcopy(self)
        start, points = self._pose.copy(), []
        for _ in range(horizon):
            _, _, terminated, truncated, _ = twin.step(twin.expert_action())
            points.append(to_frame(twin._pose[:2], start))
            if (terminated or truncated) and len(points) < horizon:
                return None
        return np.stack(points).astype(np.float32)

    def simulation_start(self) -> SimulationStart:
        """This moment as the world's simulation can go on from it (`simulate(scene, start=...)`): where
        the expert takes over from whoever drove so far, for a recording of its recovery."""
        if self._scene is None:
            raise RuntimeError("call reset() before simulation_start()")
        return SimulationStart(
            pose=tuple(float(v) for v in self._pose),
            speed=float(self._speed),
            turn=float(self._turn),
            goals_reached=self._route.reached,
            crowd=self._crowd.state(),
        )

    def world_truth(self) -> WorldTruth:
        """What the simulator knows now, for drivers that read privileged perception (never a policy's
        input): the scene, the robot's pose, and the people with their last world step's velocity."""
        if self._scene is None:
            raise RuntimeError("call reset() before world_truth()")
        people = self._people.rows
        velocities = (
            (people[-1] - people[-2]) / self.settings.dt_s if len(people) > 1 else np.zeros_like(people[-1])
        )
        return WorldTruth(
            self._scene, self._pose.copy(), people[-1].copy(), velocities, self._crowd.radii.copy()
        )

    def episode_log(self) -> EpisodeLog:
        """The episode so far (a copy): robot path, people's tracks, clearances, goals and sub-goals."""
        return self._log(copy=True)

    def _record(self) -> None:
        """Log the current world step: robot pose, people, clearance from obstacles."""
        self._robot.append(self._pose)
        self._people.append(self._crowd.positions)
        clearance = self._scene.obstacle_field.clearance(self._pose[None, :2])[0]
        self._clearance.append(clearance - self.settings.limits.radius)

    def _collided(self) -> bool:
        radius = self.settings.limits.radius
        robot, people = self._robot.rows[-1], self._people.rows[-1]
        gap = person_gaps(robot[:2], people, self._crowd.radii, radius)
        return bool(self._clearance.rows[-1] < 0 or gap < 0)

    def _observe(self) -> dict[str, Any]:
        subgoal = self._route.subgoal(self._pose[:2])
        self._subgoals.append(subgoal)
        self._frame = self._camera(self._pose, self._crowd.positions, self._crowd.headings)
        state = contract_state(np.array(self._step_poses), self.history_length, subgoal)
        return {"pixels": {"front": self._frame}, "agent_pos": state}

    def _log(self, copy: bool) -> EpisodeLog:
        take = (lambda a: a.rows.copy()) if copy else (lambda a: a.rows)
        return EpisodeLog(
            scene=self._scene,
            dt_s=self.settings.dt_s,
            robot=take(self._robot),
            people=take(self._people),
            people_radii=self._crowd.radii.copy(),
            robot_radius=self.settings.limits.radius,
            obstacle_clearance=take(self._clearance),
            subgoals=np.array(self._subgoals),
            goals_reached=self._route.reached,
            timed_out=self._timed_out,
        )

    def _info(self, final: bool) -> dict[str, Any]:
        metrics = episode_metrics(self._log(copy=False))
        info: dict[str, Any] = {"is_success": metrics["success"], "social_metrics": metrics}
        if final:
            info["episode_log"] = self.episode_log()
        return info
