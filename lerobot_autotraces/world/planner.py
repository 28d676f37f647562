"""The robot's planner: a cost-to-go field to the goal around static obstacles, and a dynamic-window local
planner over unicycle arcs that trades progress along that field against clearance from obstacles and from
where the pedestrians are about to be.

The field alone would hug corners and ignore people; the arcs alone would get trapped behind desks. Together
they make the robot slow down, swerve and turn because of what is in front of it, which is what the camera
sees, so the images predict the turns.
"""

import math
from dataclasses import dataclass

import numpy as np

from .shapes import GridMap, ObstacleField, grid_points

# The eight grid neighbours (row step, column step).
_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class RobotLimits:
    """Size and motion limits of the robot (a unicycle: forward speed and turn rate)."""

    # Radius of the disc the robot occupies (m).
    radius: float = 0.4
    # Top forward speed (m/s).
    max_speed: float = 1.2
    # Top turn rate (rad/s).
    max_turn_rate: float = 1.0
    # Forward acceleration (m/s^2).
    accel: float = 1.0
    # Hardest braking (m/s^2).
    brake: float = 2.0
    # Turn-rate acceleration (rad/s^2).
    turn_accel: float = 3.0


@dataclass(frozen=True)
class PlannerSettings:
    """How the local planner samples and scores arcs."""

    # Replanning period (s); the window of reachable velocities spans one period.
    period_s: float = 0.1
    # Arcs are rolled out this far ahead (s) ...
    horizon_s: float = 3.0
    # ... in steps of this length (s).
    rollout_step_s: float = 0.2
    # Speeds sampled across the window.
    speed_samples: int = 5
    # Turn rates sampled across the window.
    turn_samples: int = 15
    # Grid resolution of the clearance map the arcs are checked against (m).
    clearance_resolution_m: float = 0.1
    # Grid resolution of the cost-to-go field (m).
    field_resolution_m: float = 0.2
    # Extra cost per metre, in the field, of driving right next to obstacles ...
    field_comfort_cost: float = 4.0
    # ... decaying with clearance over this length (m).
    field_comfort_m: float = 0.5
    # Weight of an arc's progress along the field (its estimated arrival time).
    progress_weight: float = 1.0
    # Weight of not facing the route ahead.
    heading_weight: float = 0.3
    # Weight of passing close to obstacles.
    obstacle_weight: float = 0.3
    # Weight of passing close to where pedestrians will be.
    pedestrian_weight: float = 2.0
    # Weight of turning.
    turn_weight: float = 0.05
    # The route ahead: the farthest point in straight-line reach on the field's route this far ahead (m) ...
    route_ahead_m: float = 4.0
    # ... which arcs should face this long after their start (s) ...
    heading_time_s: float = 1.0
    # ... unless they are closer to it than this (m).
    heading_fade_m: float = 1.0
    # Decay length of the obstacle proximity cost (m).
    obstacle_scale_m: float = 0.3
    # Decay length of the pedestrian proximity cost (m).
    pedestrian_scale_m: float = 0.5
    # Arcs passing closer than this to an obstacle count as hitting it (m).
    safety_margin_m: float = 0.05
    # Coming closer to a pedestrian than this (m) ...
    personal_space_m: float = 0.2
    # ... within this time makes an arc inadmissible (s); later, it only costs.
    pedestrian_hard_s: float = 1.2
    # Where the last goal is, the speed is capped to stop within this share of the remaining distance ...
    arrival_share: float = 0.5
    # ... and an arc that comes this close to it ends there (m).
    arrival_m: float = 0.3


class NavigationField(GridMap):
    """Cost-to-go to a goal on a grid over the scene's bounds, obstacles inflated by the robot radius.

    Computed by repeated relaxation over the eight neighbours (numpy, no graph library); cells near obstacles
    cost more per metre, so routes keep their distance where there is room. Blocked and unreachable cells
    get a finite ceiling, so interpolation next to walls stays ordered.
    """

    def __init__(
        self,
        clearance: GridMap,
        bounds: tuple[float, float, float, float],
        goal: tuple[float, float],
        radius: float,
        settings: PlannerSettings,
    ) -> None:
        res = settings.field_resolution_m
        points = grid_points(bounds, res)
        free = clearance(points) - radius
        cost = 1.0 + settings.field_comfort_cost * np.exp(-np.maximum(free, 0) / settings.field_comfort_m)
        cost[free <= 0] = np.inf
        rows, cols = cost.shape
        # The four nodes around the goal start at their distance from it, so the field is centred on the goal
        # itself, not on the nearest node (a goal a little too close to an obstacle still pulls).
        row = int(np.clip((goal[1] - bounds[1]) // res, 0, rows - 2))
        col = int(np.clip((goal[0] - bounds[0]) // res, 0, cols - 2))
        around = (slice(row, row + 2), slice(col, col + 2))
        cost[around] = np.minimum(cost[around], 1.0 + settings.field_comfort_cost)
        value = np.full(cost.shape, np.inf)
        value[around] = np.linalg.norm(points[around] - np.asarray(goal), axis=-1) * cost[around]
        steps = []
        for dr, dc in _NEIGHBOURS:
            target = (slice(max(dr, 0), rows + min(dr, 0)), slice(max(dc, 0), cols + min(dc, 0)))
            source = (slice(max(-dr, 0), rows + min(-dr, 0)), slice(max(-dc, 0), cols + min(-dc, 0)))
            steps.append((target, source, res * math.hypot(dr, dc) * (cost[target] + cost[source]) / 2))
        while True:
            before = value.copy()
            for target, source, edge in steps:
                np.minimum(value[target], value[source] + edge, out=value[target])
            if np.array_equal(before, value):
                break
        ceiling = float(value[np.isfinite(value)].max()) + 10.0
        super().__init__(bounds[:2], res, np.where(np.isfinite(value), value, ceiling))

    def route(self, start: np.ndarray, length: float, directions: int = 16) -> np.ndarray:
        """Points (n, 2) down the cost-to-go from `start` for up to `length` metres (to the goal if nearer),
        walked in steps of one cell, each to the lowest of `directions` neighbours on a circle.

        Where two ways round an obstacle cost the same, this picks one, where the gradient has no direction.
        """
        angles = 2 * np.pi * np.arange(directions) / directions
        ring = self.resolution * np.stack([np.cos(angles), np.sin(angles)], -1)
        point, value = np.asarray(start, np.float64), float(self(start))
        points = [point]
        for _ in range(round(length / self.resolution)):
            candidates = point + ring
            values = self(candidates)
            best = int(values.argmin())
            if values[best] >= value:
                break
            point, value = candidates[best], float(values[best])
            points.append(point)
        return np.array(points)


def rollout(pose: np.ndarray, speeds: np.ndarray, turns: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Poses (A, K, 3) after driving each arc (speed, turn rate) for each of the times (K,), exactly."""
    v, w, t = speeds[:, None], turns[:, None], times[None, :]
    half = w * t / 2
    chord = v * t * np.sinc(half / np.pi)  # np.sinc(x) = sin(pi x) / (pi x)
    heading = pose[2] + half
    return np.stack(
        [pose[0] + chord * np.cos(heading), pose[1] + chord * np.sin(heading), pose[2] + w * t], -1
    )


class LocalPlanner:
    """Dynamic-window planner: every period, pick the best reachable (speed, turn rate) arc."""

    def __init__(self, obstacles: ObstacleField, limits: RobotLimits, settings: PlannerSettings) -> None:
        self.bounds, self.limits, self.settings = tuple(obstacles.bounds), limits, settings
        self.clearance = GridMap.clearance(obstacles, settings.clearance_resolution_m)
        self.times = settings.rollout_step_s * np.arange(
            1, round(settings.horizon_s / settings.rollout_step_s) + 1
        )
        self.field: NavigationField | None = None
        self.goal = np.zeros(2)

    def set_goal(self, goal: tuple[float, float]) -> None:
        self.goal = np.asarray(goal, dtype=np.float64)
        self.field = NavigationField(self.clearance, self.bounds, goal, self.limits.radius, self.settings)

    def _carrot(self, position: np.ndarray) -> np.ndarray:
        """The farthest point of the route ahead that the robot can drive to in a straight line: aiming at it
        makes the robot swing wide of an obstacle early instead of cutting the corner and stalling at it."""
        route = self.field.route(position, self.settings.route_ahead_m)
        steps = np.linspace(0.0, 1.0, 12)[:, None, None]
        segments = position + steps * (route[None] - position)  # (12, n, 2)
        reach = self.limits.radius + 2 * self.settings.safety_margin_m
        clear = (self.clearance(segments) > reach).all(0)
        blocked = np.flatnonzero(~clear[1:])
        return route[blocked[0] if len(blocked) else len(route) - 1]

    def _window(
        self, speed: float, turn: float, final: bool, pose: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        lim, s, dt = self.limits, self.settings, self.settings.period_s
        top = lim.max_speed
        if final:  # stop at the last goal rather than overshoot it
            remaining = float(np.linalg.norm(self.goal - pose[:2]))
            top = min(top, math.sqrt(2 * lim.brake * s.arrival_share * remaining))
        low = max(0.0, speed - lim.brake * dt)
        high = max(low, min(top, speed + lim.accel * dt))
        speeds = np.linspace(low, high, s.speed_samples)
        turns = np.linspace(
            max(-lim.max_turn_rate, turn - lim.turn_accel * dt),
            min(lim.max_turn_rate, turn + lim.turn_accel * dt),
            s.turn_samples,
        )
        grid_v, grid_w = np.meshgrid(speeds, turns, indexing="ij")
        return grid_v.ravel(), grid_w.ravel()

    def command(
        self,
        pose: np.ndarray,
        speed: float,
        turn: float,
        people: np.ndarray,
        people_velocity: np.ndarray,
        people_radius: np.ndarray,
        final: bool,
    ) -> tuple[float, float]:
        """The (speed, turn rate) to drive for the next period. People are predicted at constant velocity."""
        assert self.field is not None, "set_goal first"
        lim, s = self.limits, self.settings
        speeds, turns = self._window(speed, turn, final, pose)
        arcs = rollout(pose, speeds, turns, self.times)
        points = arcs[..., :2]
        to_go = self.field(points)
        clearance = self.clearance(points) - lim.radius
        now = float(self.clearance(pose[:2])) - lim.radius
        # Contact counts only where it gets deeper than now, so a robot that was pushed into a wall can leave.
        hits = clearance < min(s.safety_margin_m, now) - 1e-3
        proximity = np.exp(-np.maximum(clearance, 0) / s.obstacle_scale_m)

        closeness = np.zeros(points.shape[:2])
        if len(people):
            future = people[None] + self.times[:, None, None] * people_velocity[None]  # (K, P, 2)
            gaps = np.linalg.norm(points[:, :, None, :] - future[None], axis=-1) - lim.radius - people_radius
            gaps_now = np.linalg.norm(people - pose[:2], axis=-1) - lim.radius - people_radius
            intrude = (gaps < np.minimum(s.personal_space_m, gaps_now) - 1e-3).any(-1)  # moving away is fine
            hits |= intrude & (self.times <= s.pedestrian_hard_s)[None]
            discount = 0.9 ** np.arange(len(self.times))
            closeness = np.exp(-np.maximum(gaps, 0) / s.pedestrian_scale_m).sum(-1) * discount
        horizon = len(self.times)
        first_hit = np.where(hits.any(1), hits.argmax(1), horizon)
        travel = speeds * np.concatenate([[0.0], self.times])[first_hit]
        stopping = speeds**2 / (2 * lim.brake) + speeds * s.period_s
        admissible = ~hits.any(1) | (stopping <= travel)
        # An arc counts up to where it would hit something, or reach the last goal: the robot stops there.
        last = np.maximum(first_hit - 1, 0)
        if final:
            there = np.linalg.norm(points - self.goal, axis=-1) < s.arrival_m
            last = np.minimum(last, np.where(there.any(1), there.argmax(1), horizon - 1))
        used = np.arange(horizon)[None] <= last[:, None]
        count = last + 1
        last = np.arange(len(arcs)), last

        # Estimated arrival time (the arc, then full speed along the field) relative to full speed from here;
        # an arc that reaches the last goal is done when it gets there, so sooner is better.
        arrival = self.times[count - 1] + to_go[last] / lim.max_speed
        progress = (arrival - float(self.field(pose[:2])) / lim.max_speed) / s.horizon_s
        # Facing the carrot a moment ahead (before fast arcs overtake it).
        soon = np.arange(len(arcs)), np.minimum(count, np.searchsorted(self.times, s.heading_time_s) + 1) - 1
        ahead = self._carrot(pose[:2]) - arcs[soon][:, :2]
        misalignment = (1 - np.cos(arcs[soon][:, 2] - np.arctan2(ahead[:, 1], ahead[:, 0]))) / 2
        misalignment *= np.minimum(1.0, np.linalg.norm(ahead, axis=1) / s.heading_fade_m)
        proximity = (proximity * used).sum(1) / count
        gap_cost = (closeness * used).sum(1) / count
        cost = (
            s.progress_weight * progress
            + s.heading_weight * misalignment
            + s.obstacle_weight * proximity
            + s.pedestrian_weight * gap_cost
            + s.turn_weight * (turns / lim.max_turn_rate) ** 2
        )
        if not admissible.any():  # brake hard, turning towards the better-scored arcs
            best = int(np.argmin(cost))
            return max(0.0, speed - lim.brake * s.period_s), float(turns[best])
        best = int(np.argmin(np.where(admissible, cost, np.inf)))
        return float(speeds[best]), float(turns[best])
