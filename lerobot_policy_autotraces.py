"""Discovery entry point: LeRobot imports a module named exactly like a `lerobot_policy_*` distribution.

Importing the three modules registers the `autotraces` config type and the processor steps.
"""

import lerobot_autotraces.configuration_autotraces  # noqa: F401
import lerobot_autotraces.modeling_autotraces  # noqa: F401
import lerobot_autotraces.processor_autotraces  # noqa: F401
