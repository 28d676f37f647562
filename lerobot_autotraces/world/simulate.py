"""One episode: the robot drives to its goals among the scene's pedestrians, logged at every time step.

The step (20 Hz by default) is the odometry rate; cameras sample every few steps (10 Hz for bags, 4 Hz for
RECON and GNM), so every logged frame has the exact robot and pedestrian state it was rendered from.
"""

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .pedestrians import Crowd, SocialForceParams
from .planner import LocalPlanner, PlannerSettings, RobotLimits, rollout
from .recovery import RecoverySettings, TurnPushes, perturbed_start
from .scenes import Scene


@dataclass(frozen=True)
class SimulationSettings:
    """Time step, episode length and the models' settings."""

    # Integration step (s); robot poses are logged at every step (the odometry rate).
    dt_s: float = 0.05
    # An episode ends at the last goal or after this long (s).
    max_duration_s: float = 120.0
    # The last goal counts as reached within this distance (m) ...
    goal_tolerance_m: float = 0.5
    # ... an intermediate one within this distance (m), so the robot drives through it.
    waypoint_tolerance_m: float = 1.0
    # Robot size and motion limits.
    limits: RobotLimits = field(default_factory=RobotLimits)
    # Local planner.
    planner: PlannerSettings = field(default_factory=PlannerSettings)
    # Pedestrian model.
    crowd: SocialForceParams = field(default_factory=SocialForceParams)
    # Perturbed starts and pushes the planner corrects (recovery data); none by default.
    recovery: RecoverySettings = field(default_factory=RecoverySettings)


@dataclass(frozen=True)
class SimulationStart:
    """A moment of another drive to go on from (a takeover): the robot's pose and motion, the goals it has
    reached, and the crowd's `Crowd.state()`. Its JSON form (`to_json`) gives the same run back exactly."""

    # Robot pose (x, y, yaw).
    pose: tuple[float, float, float]
    # The (speed, turn rate) being driven.
    speed: float
    turn: float
    # Goals of the scene already reached, in order.
    goals_reached: int
    # The pedestrians' state (`Crowd.state()`).
    crowd: dict

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "SimulationStart":
        return cls(
            pose=tuple(float(v) for v in data["pose"]),
            speed=float(data["speed"]),
            turn=float(data["turn"]),
            goals_reached=int(data["goals_reached"]),
            crowd=data["crowd"],
        )


@dataclass
class Episode:
    """The logged run: S steps of robot state and the P pedestrians' positions and headings."""

    # The scene it ran in.
    scene: Scene
    # Time step between logged states (s).
    dt_s: float
    # Robot pose (x, y, yaw) per step (S, 3).
    robot: np.ndarray
    # The (speed, turn rate) being driven when each state was logged (S, 2).
    commands: np.ndarray
    # Pedestrian positions per step (S, P, 2).
    pedestrians: np.ndarray
    # Pedestrian headings per step (S, P).
    headings: np.ndarray
    # Pedestrian radii (P,).
    radii: np.ndarray
    # Robot radius (m).
    robot_radius: float
    # Whether the robot reached its last goal before the time limit.
    reached_goal: bool

    @property
    def times(self) -> np.ndarray:
        return self.dt_s * np.arange(len(self.robot))

    @property
    def duration_s(self) -> float:
        return self.dt_s * (len(self.robot) - 1)

    def steps_at(self, rate_hz: float) -> np.ndarray:
        """Indices of the steps a sensor running at `rate_hz` samples (a whole number of steps apart)."""
        stride = 1.0 / (rate_hz * self.dt_s)
        if rate_hz <= 0 or abs(stride - round(stride)) > 1e-6:
            raise ValueError(f"{rate_hz} Hz is not a whole number of {self.dt_s} s steps")
        return np.arange(0, len(self.robot), round(stride))

    def summary(self) -> dict[str, Any]:
        """Outcome statistics: path length, contacts and the closest approaches (for the manifest)."""
        clearance = self.scene.obstacle_field.clearance(self.robot[:, :2]) - self.robot_radius
        gaps = np.full(len(self.robot), np.inf)
        if self.pedestrians.shape[1]:
            distance = np.linalg.norm(self.pedestrians - self.robot[:, None, :2], axis=-1)
            gaps = (distance - self.radii - self.robot_radius).min(axis=1)
        return {
            "duration_s": round(self.duration_s, 3),
            "path_length_m": round(
                float(np.linalg.norm(np.diff(self.robot[:, :2], axis=0), axis=1).sum()), 3
            ),
            "reached_goal": self.reached_goal,
            "obstacle_contact_steps": int((clearance < 0).sum()),
            "pedestrian_contact_steps": int((gaps < 0).sum()),
            "min_clearance_m": round(float(clearance.min()), 3),
            "min_pedestrian_gap_m": round(float(gaps.min()), 3) if np.isfinite(gaps.min()) else None,
            "pedestrians": int(self.pedestrians.shape[1]),
        }


def simulate(
    scene: Scene, settings: SimulationSettings | None = None, start: SimulationStart | None = None
) -> Episode:
    """Run one episode of `scene`, from its start or from `start` (the planner takes over there);
    deterministic given the scene and `start` (the scene's seed drives the pedestrians' noise)."""
    settings = settings or SimulationSettings()
    dt, lim = settings.dt_s, settings.limits
    plan_every = max(1, round(settings.planner.period_s / dt))
    planner = LocalPlanner(scene.obstacle_field, lim, settings.planner)
    crowd = Crowd(scene.pedestrians, settings.crowd, seed=scene.seed)
    goals = [np.asarray(goal, dtype=np.float64) for goal in scene.robot_goals]
    # Its own stream: recovery options never change the pedestrians' noise.
    rng = np.random.default_rng([scene.seed, 1])
    pose = np.asarray(scene.robot_start, dtype=np.float64)
    speed = turn = 0.0
    target = 0
    if start is not None:
        if not 0 <= start.goals_reached < len(goals):
            raise ValueError(
                f"a start with {start.goals_reached} of {len(goals)} goals reached has no goal left"
            )
        pose, speed, turn = np.asarray(start.pose, dtype=np.float64), start.speed, start.turn
        target = start.goals_reached
        crowd.restore(start.crowd)
    elif settings.recovery.start_offset_m or settings.recovery.start_yaw_deg:
        pose = perturbed_start(scene, settings.recovery, lim.radius, rng)
    planner.set_goal(goals[target])
    push = TurnPushes(settings.recovery, dt, rng)
    robot, commands, people, headings = [], [], [], []
    reached = False
    for step in range(int(round(settings.max_duration_s / dt)) + 1):
        robot.append(pose.copy())
        commands.append((speed, turn))
        people.append(crowd.positions.copy())
        headings.append(crowd.headings.copy())
        final = target == len(goals) - 1
        tolerance = settings.goal_tolerance_m if final else settings.waypoint_tolerance_m
        if np.linalg.norm(pose[:2] - goals[target]) < tolerance:
            if final:
                reached = True
                break
            target += 1
            planner.set_goal(goals[target])
            final = target == len(goals) - 1
        if step % plan_every == 0:
            speed, turn = planner.command(
                pose, speed, turn, crowd.positions, crowd.velocities, crowd.radii, final
            )
        velocity = speed * np.array([math.cos(pose[2]), math.sin(pose[2])])
        crowd.step(dt, scene.obstacle_field, pose[:2], velocity, lim.radius)
        turn = push(turn, lim.max_turn_rate)
        pose = rollout(pose, np.array([speed]), np.array([turn]), np.array([dt]))[0, 0]
        pose[2] = math.remainder(pose[2], 2 * math.pi)
    return Episode(
        scene=scene,
        dt_s=dt,
        robot=np.array(robot),
        commands=np.array(commands),
        pedestrians=np.array(people).reshape(len(robot), len(crowd), 2),
        headings=np.array(headings).reshape(len(robot), len(crowd)),
        radii=crowd.radii.copy(),
        robot_radius=lim.radius,
        reached_goal=reached,
    )
