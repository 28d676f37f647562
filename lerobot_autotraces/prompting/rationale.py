"""Chain-of-thought rationales in LeRobot's language annotation columns (style `cot`)."""

from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from lerobot.datasets import language

COT_STYLE = "cot"


def register_cot_style(style: str = COT_STYLE) -> None:
    """Declare the rationale style as a per-frame event style, so LeRobot's language writer accepts it
    (LeRobot's extension point; called by the writer when it writes, not at import)."""
    language.EXTENDED_STYLES.add(style)
    language.STYLE_REGISTRY.add(style)
    language.EVENT_ONLY_STYLES.add(style)


def _rows_rationale(rows: Any, style: str) -> str | None:
    for row in rows or []:
        if isinstance(row, dict) and row.get("style") == style and row.get("content"):
            return str(row["content"])
    return None


def rationale_of(events: Any, persistent: Any, style: str) -> str | None:
    """The rationale text of one sample: its event row of `style`, else a persistent row of it."""
    return _rows_rationale(events, style) or _rows_rationale(persistent, style)


def batch_rationales(events: Any, persistent: Any, style: str, batch_size: int) -> list[str | None]:
    """Per-sample rationales of a collated batch (lists of row lists) or of one sample (a row list)."""

    def per_sample(column: Any) -> list[Any]:
        if column is None:
            return [None] * batch_size
        if column and isinstance(column[0], dict):
            return [column]
        if len(column) == 0 and batch_size == 1:
            return [column]
        return list(column)

    return [
        rationale_of(e, p, style) for e, p in zip(per_sample(events), per_sample(persistent), strict=True)
    ]


def load_rationale_table(root: str | Path, style: str) -> dict[int, str]:
    """Frame index -> rationale, read from the dataset's parquet files.

    LeRobot's batch collation drops the language columns, so training looks rationales up by the
    `index` every batch still carries.
    """
    table: dict[int, str] = {}
    columns = ("index", language.LANGUAGE_EVENTS, language.LANGUAGE_PERSISTENT)
    for path in sorted((Path(root) / "data").rglob("*.parquet")):
        present = [c for c in columns if c in pq.read_schema(path).names]
        if len(present) < 2:
            continue
        for row in pq.read_table(path, columns=present).to_pylist():
            text = rationale_of(
                row.get(language.LANGUAGE_EVENTS), row.get(language.LANGUAGE_PERSISTENT), style
            )
            if text:
                table[int(row["index"])] = text
    return table
