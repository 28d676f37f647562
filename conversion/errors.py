"""The run-level error: a conversion that cannot go on (bad options, unusable input, --on_error=fail)."""


class ConversionError(Exception):
    """Stops the run; `autotraces-convert` prints its one-line message and exits with status 1."""
