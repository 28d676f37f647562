"""A commanded per-step motion (dx, dy, dyaw) -> what the world's differential-drive robot can drive.

The robot cannot move sideways, so it drives the constant-curvature arc that leaves its current heading and
ends at the commanded position (the commanded heading follows from that arc; only a motion with no
displacement turns on the spot to dyaw). Like the world's robot it never reverses: a position behind it is
turned towards on the spot. The arc's speed and turn rate are scaled down together to the robot's limits,
which keeps the curvature (the path's shape) and shortens the motion; every world step then moves the
wheel commands towards them within the acceleration limits, as the world's planner does.
"""

import math

import numpy as np

from lerobot_autotraces.world.planner import RobotLimits

# A commanded displacement shorter than this (m) is a turn on the spot.
_STILL_M = 1e-3


def arc_command(action: np.ndarray, duration_s: float, limits: RobotLimits) -> tuple[float, float]:
    """(speed, turn rate) that drive `action` = (dx, dy, dyaw), in the robot frame, over `duration_s`."""
    dx, dy, dyaw = (float(v) for v in action)
    distance = math.hypot(dx, dy)
    if distance < _STILL_M:
        speed, turn = 0.0, dyaw / duration_s
    elif dx <= 0:
        speed, turn = 0.0, math.atan2(dy, dx) / duration_s
    else:
        heading_change = 2 * math.atan2(dy, dx)  # tangent-chord angle: half the arc's turn
        arc_length = distance / np.sinc(heading_change / (2 * math.pi))  # chord / (sin(a/2) / (a/2))
        speed, turn = arc_length / duration_s, heading_change / duration_s
    scale = min(1.0, limits.max_speed / max(speed, 1e-12), limits.max_turn_rate / max(abs(turn), 1e-12))
    return speed * scale, turn * scale


def accelerate(
    speed: float, turn: float, target: tuple[float, float], limits: RobotLimits, dt: float
) -> tuple[float, float]:
    """The (speed, turn rate) one world step of `dt` s later, moved towards `target` within the limits."""
    new_speed = float(np.clip(target[0], speed - limits.brake * dt, speed + limits.accel * dt))
    new_turn = float(np.clip(target[1], turn - limits.turn_accel * dt, turn + limits.turn_accel * dt))
    return (
        float(np.clip(new_speed, 0.0, limits.max_speed)),
        float(np.clip(new_turn, -limits.max_turn_rate, limits.max_turn_rate)),
    )
