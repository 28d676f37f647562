"""Discovery entry point: LeRobot imports a module named exactly like a `lerobot_policy_*` distribution."""

import lerobot_autotraces  # noqa: F401
