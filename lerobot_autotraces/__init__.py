"""AutoTraces for LeRobot: autoregressive vision-language-trajectory prediction with `<point>` tokens.

The policy classes load on first use, so the world and converter workers that import this package's
sub-modules do not pay for torch and transformers at start-up.
"""

import logging
import warnings
from importlib import import_module

# PEFT 0.22 warns at import that transformers < 5.6 is deprecated; LeRobot 0.6.1 pins transformers 5.5, so
# the warning asks for nothing a user can do and would open every command's output.
PEFT_TRANSFORMERS_WARNING = r"Support for Transformers < 5\.6 is deprecated"
warnings.filterwarnings("ignore", message=PEFT_TRANSFORMERS_WARNING, category=FutureWarning)

TORCHCODEC_FALLBACK = "'torchcodec' is installed but cannot be loaded"
PYAV_NOTICE = "torchcodec cannot load here (it needs system FFmpeg libraries): video is decoded with PyAV."


class _OneLineTorchcodecFallback(logging.Filter):
    """LeRobot falls back to PyAV by itself when torchcodec cannot load, but logs torchcodec's whole
    loading traceback (a screen per process) each time; keep one line, once."""

    said = False

    def filter(self, record: logging.LogRecord) -> bool:
        if TORCHCODEC_FALLBACK not in record.getMessage():
            return True
        if _OneLineTorchcodecFallback.said:
            return False
        _OneLineTorchcodecFallback.said = True
        record.msg, record.args, record.levelno, record.levelname = PYAV_NOTICE, (), logging.INFO, "INFO"
        return True


logging.getLogger("lerobot.utils.import_utils").addFilter(_OneLineTorchcodecFallback())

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
