"""Rationales into the dataset's `language_events` column (one assistant row of the CoT style per frame).

Not LeRobot's `LanguageColumnsWriter`: it rebuilds both language columns from its own staging tree
(which accepts only its plan / interjections / vqa modules), so rows written by other annotators
would be lost, and the `meta/info.json` update lives in its executor. This writer keeps every other
row as it is and replaces only this style's rows of the frames annotated. It uses LeRobot's own
column declarations and its one-row-group-per-episode parquet writer; each shard is written to a
temporary file, all are then renamed over the originals, and `meta/info.json` (declaring the
language columns, which makes `LeRobotDataset(...).meta.has_language_columns` true) is replaced last.
"""

import json
import os
from collections.abc import Iterable
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
from lerobot.datasets.io_utils import write_table_one_row_group_per_episode
from lerobot.datasets.language import (
    LANGUAGE_COLUMNS,
    LANGUAGE_EVENTS,
    LANGUAGE_PERSISTENT,
    column_for_style,
    language_feature_info,
)

from ..prompting.rationale import register_cot_style
from ..utils.jsonl_log import write_atomic


def rationale_row(text: str, style: str) -> dict:
    """An event row in LeRobot's field order (EVENT_ROW_FIELDS)."""
    return {"role": "assistant", "content": text, "style": style, "camera": None, "tool_calls": None}


def _rewrite(table: pa.Table, rationales: dict[int, str], annotated: set[int], style: str) -> pa.Table:
    n = table.num_rows
    names = table.column_names
    events = table.column(LANGUAGE_EVENTS).to_pylist() if LANGUAGE_EVENTS in names else [[] for _ in range(n)]
    persistent = table.column(LANGUAGE_PERSISTENT) if LANGUAGE_PERSISTENT in names else pa.array([[]] * n)
    for row, index in enumerate(table.column("index").to_pylist()):
        if index in annotated:
            kept = [r for r in events[row] or [] if r.get("style") != style]
            events[row] = kept + ([rationale_row(rationales[index], style)] if index in rationales else [])
    others = [name for name in names if name not in LANGUAGE_COLUMNS]
    columns = [table.column(name) for name in others] + [persistent, pa.array(events)]
    return pa.Table.from_arrays(columns, names=[*others, LANGUAGE_PERSISTENT, LANGUAGE_EVENTS])


def write_rationales(
    root: str | Path, rationales: dict[int, str], annotated: Iterable[int], style: str
) -> list[Path]:
    """Store `rationales` (frame index -> text) as `style` rows; frames in `annotated` without a
    rationale lose their old row of that style (never an empty one). Returns the shards written."""
    register_cot_style(style)
    if column_for_style(style) != LANGUAGE_EVENTS:
        raise ValueError(f"Style {style!r} is a persistent style; rationales are per-frame events.")
    if any(not text or not text.strip() for text in rationales.values()):
        raise ValueError("Refusing to write an empty rationale.")
    root, annotated = Path(root), set(annotated)
    staged = []
    for path in sorted((root / "data").rglob("*.parquet")):
        table = pq.read_table(path)
        has_columns = set(LANGUAGE_COLUMNS) <= set(table.column_names)
        if has_columns and not annotated.intersection(table.column("index").to_pylist()):
            continue  # nothing to change; a shard without the columns gets them (info.json declares them)
        tmp = path.with_suffix(path.suffix + ".tmp")
        write_table_one_row_group_per_episode(_rewrite(table, rationales, annotated, style), tmp)
        staged.append((tmp, path))
    for tmp, path in staged:
        os.replace(tmp, path)
    info_path = root / "meta" / "info.json"
    info = json.loads(info_path.read_text())
    features = {**info["features"], **json.loads(json.dumps(language_feature_info()))}
    if features != info["features"]:
        write_atomic(info_path, json.dumps({**info, "features": features}, indent=4, ensure_ascii=False))
    return [path for _, path in staged]
