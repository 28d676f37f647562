"""The world's own planner as a closed-loop reference: the motion it would drive over the next step.

It sees what no policy sees (the obstacle map, every person's position and velocity), plans with the
dynamic-window planner that drove the recorded episodes, and answers through the same (dx, dy, dyaw)
interface the policies use, so its scores are an upper bound measured under the same rules.
"""

import numpy as np

from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.world.planner import LocalPlanner, rollout
from lerobot_autotraces.world.scenes import Scene
from lerobot_autotraces.world.simulate import SimulationSettings


class ExpertPlanner:
    """Chains the planner's arcs over one policy step, people predicted at constant velocity."""

    def __init__(self, scene: Scene, settings: SimulationSettings) -> None:
        self.settings = settings
        self.goals = np.asarray(scene.robot_goals, dtype=np.float64).reshape(-1, 2)
        self.planner = LocalPlanner(scene.obstacle_field, settings.limits, settings.planner)
        self._target = -1

    def action(
        self,
        pose: np.ndarray,
        speed: float,
        turn: float,
        goals_reached: int,
        people: np.ndarray,
        people_velocity: np.ndarray,
        people_radii: np.ndarray,
        step_s: float,
    ) -> np.ndarray:
        """(dx, dy, dyaw) from `pose` to where the planner's arcs lead after `step_s` seconds."""
        target = min(goals_reached, len(self.goals) - 1)
        if target != self._target:
            self.planner.set_goal(tuple(self.goals[target]))
            self._target = target
        final = target == len(self.goals) - 1
        period = self.settings.planner.period_s
        start, elapsed = pose.copy(), 0.0
        while elapsed < step_s - 1e-9:
            held = min(period, step_s - elapsed)
            positions = people + elapsed * people_velocity
            speed, turn = self.planner.command(
                pose, speed, turn, positions, people_velocity, people_radii, final
            )
            pose = rollout(pose, np.array([speed]), np.array([turn]), np.array([held]))[0, 0]
            elapsed += held
        dx, dy = to_frame(pose[:2], start)
        dyaw = float(np.angle(np.exp(1j * (pose[2] - start[2]))))
        return np.array([dx, dy, dyaw], dtype=np.float32)
