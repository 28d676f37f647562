"""Wall-clock of each phase of a suite, kept across reruns so that a suite resumed over several sittings
still says what it cost: its data, each training, learning curve and evaluation, each closed-loop run.

Every phase appends one line to OUT/wall_clock.jsonl when it ends, finished or not (a kill that leaves no
line loses only that attempt's time); `summary` sums each phase's attempts, and `wall_clock_report`
renders them as OUT/wall_clock.md.
"""

import json
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from ..utils.jsonl_log import missing_fields, open_for_append, read_log, write_atomic

WALL_CLOCK_LOG = "wall_clock.jsonl"
WALL_CLOCK_REPORT = "wall_clock.md"
_FIELDS = {"phase": str, "seconds": (int, float), "finished": bool}


class WallClock:
    """Times named phases into OUT/wall_clock.jsonl (append-only; read back with `read_log`'s checks)."""

    def __init__(self, output_dir: Path):
        self.path = Path(output_dir) / WALL_CLOCK_LOG
        self.path.parent.mkdir(parents=True, exist_ok=True)
        open_for_append(self.path).close()  # a link there is refused now, before any phase runs

    @contextmanager
    def phase(self, name: str) -> Iterator[None]:
        """Time the body as phase `name`: one line when it ends, `finished: false` when it raised."""
        start = time.perf_counter()
        finished = False
        try:
            yield
            finished = True
        finally:
            record = {"phase": name, "seconds": round(time.perf_counter() - start, 1), "finished": finished}
            with open_for_append(self.path) as log:
                log.write(json.dumps(record) + "\n")

    def records(self) -> list[dict]:
        return read_log(self.path, unit="phase", check=lambda r: missing_fields(r, _FIELDS))

    def summary(self) -> dict:
        """Per phase (first-run order): seconds over all attempts and how many there were; and the total."""
        phases: dict[str, dict] = {}
        for record in self.records():
            entry = phases.setdefault(record["phase"], {"seconds": 0.0, "attempts": 0, "finished": False})
            entry["seconds"] = round(entry["seconds"] + record["seconds"], 1)
            entry["attempts"] += 1
            entry["finished"] = entry["finished"] or record["finished"]
        total = round(sum(entry["seconds"] for entry in phases.values()), 1)
        return {"phases": phases, "total_s": total}

    def write_report(self, title: str) -> dict:
        """OUT/wall_clock.md from the log; returns the summary."""
        summary = self.summary()
        write_atomic(self.path.with_name(WALL_CLOCK_REPORT), wall_clock_report(summary, title))
        return summary


def _clock(seconds: float) -> str:
    minutes, secs = divmod(round(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours} h {minutes:02d} min {secs:02d} s" if hours else f"{minutes} min {secs:02d} s"


def wall_clock_report(summary: dict, title: str) -> str:
    """Markdown: each phase's wall-clock summed over its attempts, and the suite's total."""
    lines = [
        f"# Wall-clock of {title}\n",
        "Each phase summed over every attempt (a rerun that reuses finished work adds the seconds its checks "
        "took; an attempt killed before it could write its line is not counted).\n",
        "| phase | wall-clock | attempts |",
        "|---|---|---|",
    ]
    for name, entry in summary["phases"].items():
        note = "" if entry["finished"] else " (not finished)"
        lines.append(f"| {name} | {_clock(entry['seconds'])}{note} | {entry['attempts']} |")
    lines.append(f"| **total** | **{_clock(summary['total_s'])}** | |")
    return "\n".join(lines) + "\n"
