"""Documented ranges of the settings that size memory or time, and the one check every config runs.

A checkpoint's config.json, a suite YAML and a command line are all hostile input: a frame count of 1e6 or
a retry count of -1 must be refused in one line naming the setting and its range, before anything is
allocated or started. Each config declares its ranges once, as a `{name: Range}` table, and calls
`check_ranges` where it is read.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Range:
    """The values one setting may take."""

    # Smallest value allowed (excluded when `low_open`).
    low: float
    # Largest value allowed.
    high: float
    # A count: whole numbers only.
    whole: bool = False
    # The low end itself is refused (an episode of 0 s has no step).
    low_open: bool = False
    # None is allowed and means "derived" or "the default".
    optional: bool = False

    def holds(self, value: Any) -> bool:
        if value is None:
            return self.optional
        if isinstance(value, bool) or not isinstance(value, int | float):
            return False
        if self.whole and not isinstance(value, int):
            return False
        above_low = value > self.low if self.low_open else value >= self.low
        return above_low and value <= self.high  # NaN fails both comparisons, inf the second

    def describe(self) -> str:
        kind = "a whole number" if self.whole else "a number"
        return f"{kind} in {'(' if self.low_open else '['}{_number(self.low)}, {_number(self.high)}]"


def _number(value: float) -> str:
    """4294967295 rather than 4.29497e+09, 0.001 and 1e+06 as %g writes them otherwise."""
    return str(int(value)) if float(value).is_integer() and abs(value) >= 1e6 else f"{value:g}"


def check_ranges(
    values: Mapping[str, Any],
    ranges: Mapping[str, Range],
    prefix: str = "",
    error: type[Exception] = ValueError,
) -> None:
    """Raise `error` naming (with `prefix`) the first of `values`' ranged settings out of its range.

    Settings absent from `values` are not checked (an older checkpoint may lack a newer field)."""
    for name, allowed in ranges.items():
        if name in values and not allowed.holds(values[name]):
            raise error(f"{prefix}{name} must be {allowed.describe()}, got {values[name]!r}.")


def check_fields(
    config: Any, ranges: Mapping[str, Range], prefix: str = "", error: type[Exception] = ValueError
) -> None:
    """`check_ranges` on a config object's attributes."""
    check_ranges({name: getattr(config, name) for name in ranges}, ranges, prefix, error)


# Largest image side (pixels) any command writes: a 4096x4096 frame is 48 MiB before compression.
MAX_IMAGE_SIDE = 4096


def parse_image_size(
    text: str, option: str = "--image_size", example: str = "160x120", error: type[Exception] = ValueError
) -> tuple[int, int]:
    """(width, height) of a `WIDTHxHEIGHT` option, each side in [1, MAX_IMAGE_SIDE]; refused otherwise."""
    width, _, height = text.lower().partition("x")
    if not all(side.isdigit() and 0 < int(side) <= MAX_IMAGE_SIDE for side in (width, height)):
        raise error(
            f"{option} must be WIDTHxHEIGHT with sides in [1, {MAX_IMAGE_SIDE}], e.g. {example}, not {text!r}"
        )
    return int(width), int(height)
