"""`autotraces-combine`: several converted datasets -> one LeRobotDataset, e.g. a world's train split plus
`autotraces-takeover` recordings, to train on both with stock `lerobot-train`.

    autotraces-combine --datasets=data/world/train,data/takeover/train --output_dir=data/combined

LeRobot's `aggregate_datasets` merges the frames and videos; this adds what it does not carry: the
navigation metadata (the datasets must agree on what `observation.state` and `action` mean), the
episode provenance every evaluation groups by, and the dataset card. Rationales are not carried (an
annotated source is combined without them): run `autotraces-annotate` on the result.
"""

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
from lerobot.datasets.io_utils import load_info, write_info, write_table_one_row_group_per_episode
from lerobot.datasets.language import LANGUAGE_COLUMNS

from lerobot_autotraces.cli import command
from lerobot_autotraces.dataset_contract import (
    EPISODE_SOURCES,
    NAVIGATION_METADATA,
    EpisodeSourcesError,
    NavigationMetadataError,
    read_episode_sources,
    read_navigation_metadata,
)

from .config import CombineConfig
from .errors import ConversionError
from .merge import aggregate_and_remove, publish_merged
from .output import claim_partial

# What a dataset's navigation.json says its numbers mean: combined datasets must agree on all of it.
MEANING = (
    "history_length",
    "fps",
    "goal_horizon_s",
    "goal_horizon_steps",
    "frame",
    "episode_end",
    "image_size",
)


def _provenance(root: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A source's navigation metadata and episode sources, refused by name where either is missing."""
    if not (root / "meta" / "info.json").is_file():
        raise ConversionError(f"{root} is no LeRobotDataset (no meta/info.json)")
    try:
        navigation = read_navigation_metadata(root)
    except NavigationMetadataError as error:
        raise ConversionError(str(error)) from error
    if navigation is None:
        raise ConversionError(f"{root} has no {NAVIGATION_METADATA}: convert it with autotraces-convert")
    try:
        sources = read_episode_sources(root)
    except EpisodeSourcesError as error:
        raise ConversionError(str(error)) from None
    if sources is None:
        raise ConversionError(f"{root} has no {EPISODE_SOURCES}: convert it with autotraces-convert")
    episodes = load_info(root).total_episodes
    if len(sources) != episodes:
        raise ConversionError(
            f"{root / EPISODE_SOURCES} names {len(sources)} episodes, but {root} holds {episodes}"
        )
    return navigation, sources


def _check_agree(roots: list[Path], navigations: list[dict[str, Any]]) -> None:
    first = navigations[0]
    for root, navigation in zip(roots[1:], navigations[1:], strict=True):
        differ = [
            f"{k}={navigation.get(k)!r} (not {first.get(k)!r})"
            for k in MEANING
            if navigation.get(k) != first.get(k)
        ]
        if differ:
            raise ConversionError(
                f"{root} contradicts {roots[0]}: " + ", ".join(differ) + "; nothing is written"
            )


def _check_distinct(roots: list[Path], sources: list[list[dict[str, Any]]]) -> None:
    """One recording file in two datasets would be trained on twice and split across bootstrap groups
    (recordings of one name from different files, e.g. two takeover rounds of one scene, may combine)."""
    seen: dict[tuple[str, Any], Path] = {}
    for root, episodes in zip(roots, sources, strict=True):
        for episode in episodes:
            key = (episode.get("path") or episode["recording"], episode.get("start_s"))
            if key in seen and seen[key] != root:
                raise ConversionError(
                    f"recording {key[0]} is in both {seen[key]} and {root}; nothing is written"
                )
            seen[key] = root


def _combined_navigation(roots: list[Path], navigations: list[dict[str, Any]], robot: str) -> dict[str, Any]:
    """The sources' shared meaning, their sources, robots and split, and each one's conversion settings."""
    splits = {str(n.get("split", "")) for n in navigations}
    first = navigations[0]
    return {
        **{k: first.get(k) for k in MEANING},
        **({"waypoint_spacing_s": first["waypoint_spacing_s"]} if "waypoint_spacing_s" in first else {}),
        "source": ",".join(sorted({str(n.get("source", "")) for n in navigations})),
        "robot": robot,
        "split": splits.pop() if len(splits) == 1 else "combined",
        "conversion": {"combined_from": ", ".join(str(root) for root in roots)},
        "combined_conversions": [
            {"dataset": str(r), **n.get("conversion", {})} for r, n in zip(roots, navigations, strict=True)
        ],
    }


def _check_output(out: Path, roots: list[Path], overwrite: bool) -> None:
    """Refuse an output that overlaps a source, or exists and is not a dataset this command wrote: only
    those are replaced, so a mistyped --output_dir never deletes a folder it does not own."""
    for root in roots:
        if root == out or out in root.parents or root in out.parents:
            raise ConversionError(f"--output_dir={out} overlaps --datasets entry {root}")
    if not out.exists():
        return
    if not overwrite:
        raise ConversionError(f"--output_dir={out} exists; pass --overwrite=true to replace it")
    try:
        written_here = "combined_from" in (read_navigation_metadata(out) or {}).get("conversion", {})
    except NavigationMetadataError:
        written_here = False
    if not out.is_dir() or not written_here:
        raise ConversionError(
            f"--output_dir={out} exists and is no dataset autotraces-combine wrote; it is not replaced: "
            "choose another --output_dir"
        )


def _staged(root: Path, stage: Path) -> Path:
    """A view of `root` whose info.json carries no robot type (LeRobot merges only equal robot types) and
    no rationales (an annotated and a plain dataset differ in their language columns, which LeRobot
    refuses to merge): its meta/ copied, its videos linked, its data linked or, where annotated, rewritten
    without the language columns."""
    stage.mkdir(parents=True)
    shutil.copytree(root / "meta", stage / "meta")
    if (root / "videos").exists():
        (stage / "videos").symlink_to((root / "videos").resolve(), target_is_directory=True)
    info = load_info(stage)
    rationales = [name for name in LANGUAGE_COLUMNS if name in info.features]
    if rationales:
        for shard in sorted((root / "data").rglob("*.parquet")):
            target = stage / shard.relative_to(root)
            target.parent.mkdir(parents=True, exist_ok=True)
            write_table_one_row_group_per_episode(pq.read_table(shard).drop_columns(rationales), target)
        for name in rationales:
            del info.features[name]
    else:
        (stage / "data").symlink_to((root / "data").resolve(), target_is_directory=True)
    info.robot_type = None
    write_info(info, stage)
    return stage


def combine(cfg: CombineConfig) -> dict[str, Any]:
    """Write the combined dataset at cfg.output_dir, whole or not at all; returns its counts.

    Everything is built in this run's `OUT.partial-<pid>` (removed by the next run if this one is
    killed) and moved into place last."""
    out = cfg.output_dir.resolve()
    roots = [root.resolve() for root in cfg.roots]
    twice = sorted({str(root) for root in roots if roots.count(root) > 1})
    if twice:
        raise ConversionError(f"--datasets names {', '.join(twice)} more than once")
    _check_output(out, roots, cfg.overwrite)
    navigations, sources = zip(*(_provenance(root) for root in roots), strict=True)
    _check_agree(roots, list(navigations))
    _check_distinct(roots, list(sources))
    partial = claim_partial(out)
    try:
        staged = [_staged(root, partial / f"stage{i:03d}") for i, root in enumerate(roots)]
        merged = aggregate_and_remove(staged, partial / "dataset", cfg.repo_id, remove=False)
        robot = ",".join(sorted({r for n in navigations for r in str(n.get("robot", "")).split(",") if r}))
        episodes = [s for group in sources for s in group]
        navigation = _combined_navigation(cfg.roots, list(navigations), robot)
        recordings = len({source.get("path") or source["recording"] for source in episodes})
        counts = publish_merged(merged, cfg.repo_id, episodes, navigation, recordings)
        if out.exists():
            shutil.rmtree(out)
        os.replace(merged, out)
    finally:
        shutil.rmtree(partial, ignore_errors=True)  # stages are links only: the sources' files stay
    return {"output_dir": str(cfg.output_dir), "datasets": len(roots), **counts}


@command("autotraces-combine", bad_input=(ConversionError,))
def main(cfg: CombineConfig) -> None:
    print(json.dumps(combine(cfg)))


if __name__ == "__main__":
    main()
