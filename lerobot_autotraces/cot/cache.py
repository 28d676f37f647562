"""Append-only JSONL of finished samples, keyed by (frame index, prompt hash).

One line per finished sample, flushed as it finishes, so a killed run loses only the requests in
flight, and a rerun skips every sample whose prompt (hence answer) would be the same. The prompt hash
covers every setting that shapes the answer (backend, model, prompt, pictures), so records made with
other settings stay in the file but are never reused. Failed samples are recorded too (for the record),
but only done ones are skipped: a rerun retries the failures. The file is read back as every resumed
JSONL is (`lerobot_autotraces.utils.jsonl_log`): a line cut short by a kill at the end is dropped (its
sample is asked again); a broken line elsewhere, a line that is no record, or one sample done twice is
refused (`JsonlLogError`).
"""

import json
import os
from pathlib import Path
from typing import Any

from ..utils.jsonl_log import missing_fields, open_for_append, read_log

STATUSES = ("done", "failed")


def _record_problem(record: dict[str, Any]) -> str | None:
    problem = missing_fields(record, {"index": int, "prompt_hash": str, "status": str})
    if problem is None and record["status"] not in STATUSES:
        problem = f"'status' is {record['status']!r}, not one of {STATUSES}"
    if problem is None and record["status"] == "done":
        problem = missing_fields(record, {"rationale": str})
    return problem


def _done_key(record: dict[str, Any]) -> tuple[int, str] | None:
    return (record["index"], record["prompt_hash"]) if record["status"] == "done" else None


class ResultCache:
    def __init__(self, path: Path) -> None:
        self.path = path
        self.done: dict[tuple[int, str], dict[str, Any]] = {}
        records = read_log(
            path,
            unit="sample",
            check=_record_problem,
            key=_done_key,
            describe=lambda key: f"frame {key[0]} done for prompt {key[1]}",
            fix="delete that line to keep the rest of the cache, or the file to annotate again",
        )
        for record in records:
            if (key := _done_key(record)) is not None:
                self.done[key] = record
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file = None  # opened by the first append

    def get(self, index: int, prompt_hash: str) -> dict[str, Any] | None:
        return self.done.get((index, prompt_hash))

    def append(self, record: dict[str, Any]) -> None:
        if self._file is None:
            self._file = open_for_append(self.path)
        self._file.write(json.dumps(record, ensure_ascii=False) + "\n")
        self._file.flush()
        if record.get("status") == "done":
            self.done[(int(record["index"]), record["prompt_hash"])] = record

    def close(self) -> None:
        if self._file is None:
            return
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self._file = None
