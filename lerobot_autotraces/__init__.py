"""AutoTraces for LeRobot: autoregressive vision-language-trajectory prediction with `<point>` tokens.

The policy classes load on first use, so the world and converter workers that import this package's
sub-modules do not pay for torch and transformers at start-up.
"""

import warnings
from importlib import import_module

# PEFT 0.22 warns at import that transformers < 5.6 is deprecated; LeRobot 0.6.1 pins transformers 5.5, so
# the warning asks for nothing a user can do and would open every command's output.
PEFT_TRANSFORMERS_WARNING = r"Support for Transformers < 5\.6 is deprecated"
warnings.filterwarnings("ignore", message=PEFT_TRANSFORMERS_WARNING, category=FutureWarning)

_EXPORTS = {
    "AutoTracesConfig": ".configuration_autotraces",
    "AutoTracesPolicy": ".modeling_autotraces",
    "make_autotraces_pre_post_processors": ".processor_autotraces",
}

__all__ = list(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        # A policy is loaded with its saved processors, whose steps must be registered by then.
        import_module(".processor_autotraces", __name__)
        return getattr(import_module(_EXPORTS[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
