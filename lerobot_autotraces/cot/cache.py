"""Append-only JSONL of finished samples, keyed by (frame index, prompt hash).

One line per finished sample, flushed as it finishes, so a killed run loses only the requests in
flight, and a rerun skips every sample whose prompt (hence answer) would be the same. Lines cut short
by a kill are skipped on reading. Failed samples are recorded too (for the record), but only done
ones are skipped: a rerun retries the failures.
"""

import json
import logging
import os
from pathlib import Path
from typing import Any

logger = logging.getLogger(__name__)


class ResultCache:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: dict[tuple[int, str], dict[str, Any]] = {}
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists():
            self._load()
        self._file = path.open("a", encoding="utf-8")
        if self._file.tell() > 0 and not path.read_bytes().endswith(b"\n"):
            self._file.write("\n")  # end a line cut short by a kill before appending

    def _load(self) -> None:
        skipped = 0
        with self.path.open(encoding="utf-8") as lines:
            for line in lines:
                try:
                    record = json.loads(line)
                except json.JSONDecodeError:
                    skipped += 1
                    continue
                if record.get("status") == "done":
                    self.done[(int(record["index"]), record["prompt_hash"])] = record
        if skipped:
            logger.warning(
                "Skipped %d unreadable line(s) of %s (a run was killed mid-write).", skipped, self.path
            )

    def get(self, index: int, prompt_hash: str) -> dict[str, Any] | None:
        return self.done.get((index, prompt_hash))

    def append(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, ensure_ascii=False) + "\n")
        self._file.flush()
        if record.get("status") == "done":
            self.done[(int(record["index"]), record["prompt_hash"])] = record

    def close(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
