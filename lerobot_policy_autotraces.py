"""Discovery entry point: LeRobot imports a module named exactly like a `lerobot_policy_*` distribution.

Importing the modules registers the `autotraces` config type, the processor steps and the
`autotraces_social_nav` env type.
"""

import lerobot_autotraces.configuration_autotraces  # noqa: F401
import lerobot_autotraces.envs  # noqa: F401
import lerobot_autotraces.modeling_autotraces  # noqa: F401
import lerobot_autotraces.processor_autotraces  # noqa: F401
