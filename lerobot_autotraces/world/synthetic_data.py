"""Benchmark data from the synthetic world: seeded recordings -> autotraces-convert -> rationales.

Two worlds: the training families, whose recordings are split train / val / test by recording, and a
held-out family that is test only (the paper's cross-scene setting). Every step is skipped when its
output is complete, so a rerun resumes.
"""

import json
import logging
from dataclasses import dataclass
from pathlib import Path

from conversion.convert import ConvertConfig, convert

from ..cot.annotate import run as annotate
from ..cot.configuration_annotate import AnnotateConfig, AnnotateDatasetConfig
from .configuration_synthetic import SyntheticDataSpec
from .configuration_world import WorldConfig
from .export import MANIFEST, generate
from .recovery import RecoverySettings
from .scenes import corpus_scene_seed

logger = logging.getLogger(__name__)


# The suite's two worlds under output_dir/raw: the training families' and the held-out family's.
WORLDS = ("scenes", "held_out_scene")


def family_list(families: str) -> list[str]:
    return [f.strip() for f in families.split(",") if f.strip()]


@dataclass(frozen=True)
class SyntheticData:
    """Roots of the converted splits."""

    train: Path
    val: Path
    test: Path
    held_out_scene: Path


def record_world(
    folder: Path,
    families: str,
    episodes: int,
    seed: int,
    workers: int,
    recovery: RecoverySettings | None = None,
) -> None:
    """`autotraces-world` SCAND bags in `folder` (skipped when its manifest is there)."""
    if (folder / MANIFEST).is_file():
        return
    generate(
        WorldConfig(
            output_dir=folder,
            format="scand",
            episodes=episodes,
            families=families,
            seed=seed,
            workers=workers,
            recovery=recovery or RecoverySettings(),
            overwrite=True,
        )
    )


def convert_world(raw: Path, out: Path, repo_id: str, seed: int, workers: int, **splits) -> None:
    """`raw`'s bags converted into `out` (skipped when its report is there); `splits` are ConvertConfig's."""
    if (out / "conversion_report.json").is_file():
        return
    convert(
        ConvertConfig(
            source="scand",
            raw_dir=raw,
            output_dir=out,
            seed=seed,
            workers=workers,
            repo_id=repo_id,
            overwrite=True,
            **splits,
        )
    )


def planned_scene_seeds(spec: SyntheticDataSpec) -> dict[int, str]:
    """The scene seed of every recording the suite's worlds will hold, before any is generated: what a
    closed-loop episode must never replay (its scene is seeded directly by its seed)."""
    seeds = {}
    worlds = (
        (WORLDS[0], family_list(spec.families), spec.episodes, spec.seed),
        (WORLDS[1], family_list(spec.held_out_family), spec.held_out_episodes, spec.seed + 1000),
    )
    for world, families, episodes, seed in worlds:
        for index in range(episodes):
            family = families[index % len(families)] if families else "?"
            seeds[corpus_scene_seed(seed, index)] = f"raw/{world} recording {index} ({family})"
    return seeds


def recorded_scene_seeds(output_dir: Path) -> dict[int, str]:
    """The `scene_seed` of every file listed in the suite's world manifests (raw/*/world_manifest.json)
    that exist, each with the file it belongs to."""
    seeds = {}
    for world in WORLDS:
        manifest = Path(output_dir) / "raw" / world / MANIFEST
        if not manifest.is_file():
            continue
        for entry in json.loads(manifest.read_text()).get("files", []):
            if "scene_seed" in entry:
                seeds.setdefault(int(entry["scene_seed"]), f"raw/{world}/{entry.get('file', '?')}")
    return seeds


def prepare_synthetic_data(
    spec: SyntheticDataSpec, output_dir: Path, repo_prefix: str = "synthetic"
) -> SyntheticData:
    """World -> convert -> annotate under `output_dir` (raw/, data/); returns the split roots."""
    raw, data = output_dir / "raw", output_dir / "data"
    logger.info("== synthetic world: %d recordings of %s", spec.episodes, spec.families)
    record_world(raw / "scenes", spec.families, spec.episodes, spec.seed, spec.workers)
    record_world(
        raw / "held_out_scene", spec.held_out_family, spec.held_out_episodes, spec.seed + 1000, spec.workers
    )
    logger.info("== convert")
    convert_world(
        raw / "scenes",
        data / "scenes",
        f"{repo_prefix}/scenes",
        spec.seed,
        spec.workers,
        test_fraction=spec.test_fraction,
        val_fraction=spec.val_fraction,
    )
    held_out_raw = raw / "held_out_scene"
    split_file = held_out_raw / "traj_names.txt"
    split_file.write_text("\n".join(sorted(p.stem for p in held_out_raw.glob("*.bag"))) + "\n")
    held_out, repo_id = data / "held_out_scene", f"{repo_prefix}/held_out"
    convert_world(held_out_raw, held_out, repo_id, spec.seed, spec.workers, split_file=split_file)
    result = SyntheticData(
        train=data / "scenes" / "train",
        val=data / "scenes" / "val",
        test=data / "scenes" / "test",
        held_out_scene=data / "held_out_scene" / "test",
    )
    marker = result.train / "meta" / "cot_annotations" / "report.json"
    if spec.annotate and not marker.is_file():
        logger.info("== rationales (geometric backend)")
        annotate(
            AnnotateConfig(dataset=AnnotateDatasetConfig(root=result.train, repo_id=f"{repo_prefix}/train"))
        )
    return result
