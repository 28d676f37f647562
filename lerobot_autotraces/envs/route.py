"""The scene's goals in order, and the goal point `observation.state` carries towards them.

A converted dataset's goal is where the recorded robot was `goal_horizon_s` (30 s) later, clamped to the
episode's end: a point on a collision-free route, about 30 s x 1.1 m/s = 33 m ahead along it, or the final
pose once that is nearer. The environment gives the same: the point `reach_m` ahead along the world's own
route (the planner's cost-to-go field around the static obstacles, robot radius included) from the robot
through the goals it has still to visit, or the final goal once the route there is shorter than `reach_m`.
"""

import numpy as np

from lerobot_autotraces.world.planner import NavigationField, PlannerSettings
from lerobot_autotraces.world.scenes import Scene
from lerobot_autotraces.world.shapes import GridMap


def _along(points: np.ndarray, distance: float) -> np.ndarray:
    """The point `distance` metres along the polyline `points` (its end if it is shorter)."""
    legs = np.linalg.norm(np.diff(points, axis=0), axis=1)
    travelled = np.concatenate([[0.0], np.cumsum(legs)])
    if distance >= travelled[-1]:
        return points[-1].copy()
    i = int(np.searchsorted(travelled, distance, side="right")) - 1
    share = (distance - travelled[i]) / legs[i]
    return points[i] + share * (points[i + 1] - points[i])


class GoalRoute:
    """Which goal the robot heads for now, and the goal point of the state (world frame)."""

    def __init__(
        self,
        scene: Scene,
        robot_radius: float,
        settings: PlannerSettings,
        reach_m: float,
        goal_tolerance_m: float,
        waypoint_tolerance_m: float,
    ) -> None:
        self.goals = np.asarray(scene.robot_goals, dtype=np.float64).reshape(-1, 2)
        self.reach_m, self.goal_tolerance_m, self.waypoint_tolerance_m = (
            reach_m,
            goal_tolerance_m,
            waypoint_tolerance_m,
        )
        clearance = GridMap.clearance(scene.obstacle_field, settings.clearance_resolution_m)
        self.fields = [
            NavigationField(clearance, scene.bounds, tuple(goal), robot_radius, settings)
            for goal in self.goals
        ]
        # Goal i to goal i + 1: fixed, so routed once; the search stops near the goal, which ends each leg.
        self.legs = [
            np.concatenate([field.route(start, reach_m)[1:], goal[None]])
            for start, goal, field in zip(self.goals[:-1], self.goals[1:], self.fields[1:], strict=True)
        ]
        self.reached = 0

    @property
    def done(self) -> bool:
        return self.reached == len(self.goals)

    def update(self, position: np.ndarray) -> bool:
        """Count the current goal as reached when the robot is within its tolerance (the final goal's, or
        the looser one of a goal on the way, as in the world's episodes); True once the final one is."""
        if not self.done:
            final = self.reached == len(self.goals) - 1
            tolerance = self.goal_tolerance_m if final else self.waypoint_tolerance_m
            if np.linalg.norm(position - self.goals[self.reached]) < tolerance:
                self.reached += 1
        return self.done

    def subgoal(self, position: np.ndarray) -> np.ndarray:
        """The point `reach_m` ahead along the route from `position` through the goals still to visit."""
        if self.done:
            return self.goals[-1].copy()
        target = self.reached
        head = self.fields[target].route(position, self.reach_m)
        points = np.concatenate([head, self.goals[target][None], *self.legs[target:]])
        return _along(points, self.reach_m)
