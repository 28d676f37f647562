"""Append-only JSONL files that a rerun resumes from, read back without trusting them.

A run appends one JSON object per line, flushed as each unit of work ends, and a rerun reads them to skip
what is done. What a kill or a person can leave there is handled one way for every such file:

- a torn last line (not valid JSON, or not ending in a newline: a kill during the write) is dropped with
  a warning that its work will be redone, and the file is rewritten without it, atomically, so later
  appends start on a clean line;
- any other line that is not a JSON object, or not a record of this file (`check`), is corruption: refused
  naming the file and the line;
- every row's `settings` must be this run's (not only the first row's): refused naming the setting;
- two rows with the same `key` are refused naming the key and both lines.
"""

import errno
import json
import logging
import os
from collections.abc import Callable, Hashable
from pathlib import Path
from typing import Any, TextIO

logger = logging.getLogger(__name__)


class JsonlLogError(ValueError):
    """The file cannot be resumed from; the message names the file, the line and what is wrong."""


def read_log(
    path: Path,
    *,
    unit: str,
    check: Callable[[dict[str, Any]], str | None] | None = None,
    settings: dict[str, Any] | None = None,
    key: Callable[[dict[str, Any]], Hashable | None] | None = None,
    describe: Callable[[Any], str] = str,
    fix: str = "delete that line to keep the rest, or the file to start over",
    repair: bool = True,
) -> list[dict[str, Any]]:
    """The records of `path` (none when it does not exist), in file order.

    `unit` names what one line records ("episode", "sample") in messages. `check(record)` returns what is
    wrong with a record, or None. `settings`: what every record's "settings" must equal. `key(record)`: a
    record's identity (None: not checked), `describe(key)` names it. `fix`: how to get past a refusal.
    `repair=False` drops a torn last line without rewriting the file (for a file another run owns)."""
    path = Path(path)
    if not path.is_file():
        return []
    data = path.read_bytes()
    pieces = data.split(b"\n")  # the last piece is b"" when the file ends in a newline
    starts = [0]
    for piece in pieces[:-1]:
        starts.append(starts[-1] + len(piece) + 1)
    filled = [i for i, piece in enumerate(pieces) if piece.strip()]
    # Bytes to keep: all but a whitespace tail with no newline, which a later append would run into.
    keep = len(data) if not pieces[-1] or pieces[-1].strip() else starts[-1]
    records: list[tuple[int, dict[str, Any]]] = []
    for i in filled:
        try:
            record = json.loads(pieces[i])
        except (json.JSONDecodeError, UnicodeDecodeError):
            record = None
        if i == filled[-1] and (record is None or i == len(pieces) - 1):
            keep = starts[i]
            logger.warning(
                "%s: line %d is cut short (a run was killed while writing it); dropped: its %s will be "
                "redone.",
                path,
                i + 1,
                unit,
            )
            break
        if record is None:
            raise JsonlLogError(f"{path} line {i + 1} is not valid JSON: the file is corrupt ({fix}).")
        problem = "it is not a JSON object" if not isinstance(record, dict) else check and check(record)
        if problem:
            raise JsonlLogError(f"{path} line {i + 1} is no {unit} record: {problem} ({fix}).")
        records.append((i + 1, record))
    if settings is not None:
        for number, record in records:
            if record.get("settings") != settings:
                raise JsonlLogError(
                    f"{path} line {number} was run with other settings "
                    f"({_differences(record.get('settings'), settings)}); {fix}."
                )
    if key is not None:
        seen: dict[Hashable, int] = {}
        for number, record in records:
            identity = key(record)
            if identity is None:
                continue
            if identity in seen:
                raise JsonlLogError(
                    f"{path} holds {describe(identity)} twice (lines {seen[identity]} and {number}); {fix}."
                )
            seen[identity] = number
    if keep < len(data) and repair:
        write_atomic(path, data[:keep])
    return [record for _, record in records]


def _differences(theirs: Any, ours: dict[str, Any]) -> str:
    if not isinstance(theirs, dict):
        return f"settings {theirs!r}, this run: {ours!r}"
    names = [n for n in {**ours, **theirs} if theirs.get(n) != ours.get(n)]
    return ", ".join(f"{n}={theirs.get(n)!r} (this run: {ours.get(n)!r})" for n in names)


def open_for_append(path: Path) -> TextIO:
    """`path` opened to append lines (created if missing), never through a symbolic link: a link left in a
    folder someone else made could point the appends at any file. Refused (`JsonlLogError`) naming it."""
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, 0o644)
    except OSError as err:
        if err.errno != errno.ELOOP:
            raise
        raise JsonlLogError(
            f"{path} is a symbolic link (to {os.readlink(path)}); this file is appended to in place: remove "
            "the link"
        ) from None
    return os.fdopen(fd, "a", encoding="utf-8")


def write_atomic(path: Path, data: bytes | str) -> None:
    """Replace `path` with `data` (text is UTF-8) atomically: a reader sees the old file, the whole new one,
    or none; never a part."""
    partial = path.with_name(f".{path.name}.partial-{os.getpid()}")
    with partial.open("wb") as out:
        out.write(data.encode() if isinstance(data, str) else data)
        out.flush()
        os.fsync(out.fileno())
    os.replace(partial, path)


def missing_fields(record: dict[str, Any], fields: dict[str, type | tuple[type, ...]]) -> str | None:
    """What is wrong with `record`'s `fields` (name -> type), or None: a `check` for `read_log`."""
    for name, kind in fields.items():
        if name not in record:
            return f"it has no {name!r}"
        value = record[name]
        if isinstance(value, bool) and bool not in (kind if isinstance(kind, tuple) else (kind,)):
            return f"{name!r} is {value!r}"
        if not isinstance(value, kind):
            return f"{name!r} is {value!r}"
    return None
