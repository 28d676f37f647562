"""AutoTraces for LeRobot: autoregressive vision-language-trajectory prediction with `<point>` tokens."""

from .configuration_autotraces import AutoTracesConfig
from .modeling_autotraces import AutoTracesPolicy
from .processor_autotraces import make_autotraces_pre_post_processors

__all__ = ["AutoTracesConfig", "AutoTracesPolicy", "make_autotraces_pre_post_processors"]
