"""Timing hooks the benchmark scripts share: where a policy's time goes inside one call."""

import statistics
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager


class PartTimer:
    """Seconds spent in the wrapped callables during one re-plan."""

    def __init__(self) -> None:
        self.seconds: dict[str, float] = defaultdict(float)

    def wrap(self, owner: object, name: str, part: str, when=lambda *a, **k: True) -> None:
        original = getattr(owner, name)

        def timed(*args, **kwargs):
            if not when(*args, **kwargs):
                return original(*args, **kwargs)
            start = time.perf_counter()
            try:
                return original(*args, **kwargs)
            finally:
                self.seconds[part] += time.perf_counter() - start

        setattr(owner, name, timed)


@contextmanager
def timed_decode_calls(policy) -> Iterator[list[float]]:
    """The start time of every `decode` call the loop makes (prefill first, then one per cached step)."""
    starts: list[float] = []
    decode = policy.model.backbone.decode

    def timed(*args, **kwargs):
        starts.append(time.perf_counter())
        return decode(*args, **kwargs)

    policy.model.backbone.decode = timed
    try:
        yield starts
    finally:
        del policy.model.backbone.decode


def spread(values: list[float]) -> dict[str, float]:
    """Median with the quartiles and extremes, so a reader sees how much the repeats disagree."""
    q1, median, q3 = statistics.quantiles(values, n=4) if len(values) > 1 else (values[0],) * 3
    return {"median": median, "q1": q1, "q3": q3, "min": min(values), "max": max(values), "n": len(values)}
