"""`autotraces-demo`: the whole product on a laptop CPU, offline, with a report to look at.

    autotraces-demo --output_dir=outputs/demo            # SmolLM2-135M backbone, under 20 min on 2 cores
    autotraces-demo --output_dir=outputs/demo --quick=true  # tiny backbone, a few steps (CI)

Synthetic world (SCAND-style ROS1 bags) -> autotraces-convert -> autotraces-annotate (offline
geometric rationales) -> stage 1 -> stage 2 (stock lerobot-train) -> the text baseline, ACT and
constant velocity -> autotraces-eval on a held-out split and a held-out scene family -> report.md.
Every stage is skipped when its output is already there, so a rerun resumes.
"""

import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import draccus

from conversion.convert import ConvertConfig, convert

from .cot.annotate import AnnotateConfig, AnnotateDatasetConfig
from .cot.annotate import run as annotate
from .eval.benchmark import BenchmarkConfig, DatasetSpec, MethodSpec, run_benchmark, train_method
from .world.export import WorldConfig, generate

logger = logging.getLogger(__name__)

TRAIN_FAMILIES = "corridor,plaza,street"
HELD_OUT_FAMILY = "office"


@dataclass
class DemoConfig:
    # Folder for everything the demo writes (raw files, datasets, runs, evaluations, report.md).
    output_dir: Path = Path("outputs/demo")
    # Tiny random backbone and a few steps: checks the pipeline in minutes, results mean nothing.
    quick: bool = False
    # Worker processes for the world and the converter.
    workers: int = 2
    # Seed of the world and of the splits.
    seed: int = 0


@dataclass(frozen=True)
class DemoScale:
    """How big each stage is; the full demo is sized to finish within 20 minutes on 2 CPU cores."""

    backbone: str
    train_episodes: int
    held_out_episodes: int
    stage1_steps: int
    stage2_steps: int
    text_steps: int
    act_steps: int
    video_frames: int
    eval_samples: int
    # Peak learning rate of every AutoTraces run (the paper's 2e-5 / 2e-4 need far more steps).
    learning_rate: float


# Sized for 20 minutes on 2 cores (measured 15 min 43 s). The `text` baseline's steps are longer (history
# and answers written as digits): its 40 steps take ~3 min against ~4.5 min for stage 1 + stage 2.
FULL = DemoScale("smollm2", 10, 3, 16, 100, 40, 100, 4, 16, 1e-3)
QUICK = DemoScale("tiny", 4, 2, 2, 4, 2, 4, 2, 8, 1e-3)

# Stage 2 on a short budget: the parts that start untrained (new token rows, text head, point modules)
# learn faster, and the L1 term is scaled down so that its gradients in the shared LoRA weights do not
# drown the cross-entropy that closes each answer after exactly T points.
SHORT_BUDGET_STAGE2 = [
    "--policy.optimizer_text_head_lr_scale=10",
    "--policy.optimizer_point_modules_lr_scale=3",
    "--policy.point_loss_weight=0.2",
]


def _lerobot_args(steps: int, batch_size: int = 4) -> list[str]:
    return [
        f"--steps={steps}",
        f"--save_freq={steps}",
        f"--batch_size={batch_size}",
        "--num_workers=0",
        "--log_freq=10",
        "--policy.device=cpu",
        "--policy.push_to_hub=false",
    ]


def _autotraces_args(scale: DemoScale, steps: int) -> list[str]:
    return [
        *_lerobot_args(steps, batch_size=2),
        f"--policy.optimizer_lr={scale.learning_rate}",
        f"--policy.backbone={scale.backbone}",
        f"--policy.video_frames={scale.video_frames}",
    ]


def make_world(cfg: DemoConfig, scale: DemoScale) -> tuple[Path, Path]:
    raw = cfg.output_dir / "raw"
    worlds = {
        raw / "scenes": (TRAIN_FAMILIES, scale.train_episodes, cfg.seed),
        raw / "held_out_scene": (HELD_OUT_FAMILY, scale.held_out_episodes, cfg.seed + 1000),
    }
    for folder, (families, episodes, seed) in worlds.items():
        if not (folder / "world_manifest.json").is_file():
            generate(
                WorldConfig(
                    output_dir=folder,
                    format="scand",
                    episodes=episodes,
                    families=families,
                    seed=seed,
                    workers=cfg.workers,
                    overwrite=True,
                )
            )
    return raw / "scenes", raw / "held_out_scene"


def make_datasets(cfg: DemoConfig, scenes: Path, held_out: Path) -> tuple[Path, Path]:
    data = cfg.output_dir / "data"
    if not (data / "scenes" / "conversion_report.json").is_file():
        convert(
            ConvertConfig(
                source="scand",
                raw_dir=scenes,
                output_dir=data / "scenes",
                test_fraction=0.25,
                seed=cfg.seed,
                workers=cfg.workers,
                repo_id="demo/scenes",
                overwrite=True,
            )
        )
    if not (data / "held_out_scene" / "conversion_report.json").is_file():
        names = sorted(p.stem for p in held_out.glob("*.bag"))
        split_file = held_out / "traj_names.txt"
        split_file.write_text("\n".join(names) + "\n")
        convert(
            ConvertConfig(
                source="scand",
                raw_dir=held_out,
                output_dir=data / "held_out_scene",
                split_file=split_file,
                seed=cfg.seed,
                workers=cfg.workers,
                repo_id="demo/held_out",
                overwrite=True,
            )
        )
    return data / "scenes", data / "held_out_scene"


def run(cfg: DemoConfig) -> Path:
    """Run every stage (resuming finished ones) and write OUT/report.md."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    scale = QUICK if cfg.quick else FULL
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}

    def stage(name: str, fn, *args):
        logger.info("== %s", name)
        start = time.perf_counter()
        result = fn(*args)
        timings[name] = time.perf_counter() - start
        return result

    scenes, held_out = stage("world", make_world, cfg, scale)
    data, held_out_data = stage("convert", make_datasets, cfg, scenes, held_out)
    train = DatasetSpec(name="train", root=str(data / "train"), repo_id="demo/scenes_train")
    marker = data / "train" / "meta" / "cot_annotations" / "report.json"
    if not marker.is_file():
        config = AnnotateConfig(dataset=AnnotateDatasetConfig(root=data / "train", repo_id=train.repo_id))
        stage("annotate", annotate, config)
    runs = cfg.output_dir / "runs"
    stage1 = MethodSpec(
        name="autotraces-stage1",
        train_args=[
            "--policy.type=autotraces",
            "--policy.stage=1",
            *_autotraces_args(scale, scale.stage1_steps),
        ],
    )
    stage1_checkpoint = stage("stage 1", train_method, stage1, train, runs / stage1.name)
    methods = [
        MethodSpec(
            name="autotraces-point",
            train_args=[
                f"--policy.path={stage1_checkpoint}",
                "--policy.stage=2",
                f"--policy.optimizer_lr={scale.learning_rate}",
                *SHORT_BUDGET_STAGE2,
                *_lerobot_args(scale.stage2_steps, batch_size=2),
            ],
        ),
        MethodSpec(
            name="llava-video-text",
            train_args=[
                "--policy.type=autotraces",
                "--policy.trajectory_mode=text",
                # Enough for T = 10 written as text (about 14 tokens a waypoint), the longest evaluated.
                "--policy.max_new_tokens=168",
                *_autotraces_args(scale, scale.text_steps),
            ],
        ),
        MethodSpec(
            name="act",
            train_args=[
                "--policy.type=act",
                "--policy.pretrained_backbone_weights=null",
                "--policy.chunk_size=20",
                "--policy.n_action_steps=20",
                *_lerobot_args(scale.act_steps, batch_size=8),
            ],
        ),
        MethodSpec(name="constant_velocity", baseline="constant_velocity"),
    ]
    suite = BenchmarkConfig(
        name="demo",
        train_dataset=train,
        test_datasets=[
            DatasetSpec(name="held_out_split", root=str(data / "test"), repo_id="demo/scenes_test"),
            DatasetSpec(
                name="held_out_scene", root=str(held_out_data / "test"), repo_id="demo/held_out_test"
            ),
        ],
        methods=methods,
        output_dir=str(cfg.output_dir / "benchmark"),
        max_samples=scale.eval_samples,
        # One batch per horizon: a cached decoding step costs about the same for 1 or 24 samples on CPU.
        batch_size=scale.eval_samples,
    )
    results = stage("train + evaluate", run_benchmark, suite)
    report = write_report(cfg, scale, suite, results, timings)
    logger.info("Report: %s", report)
    return report


def _l2(rows: list[dict], policy: str, horizon: str = "10") -> float | None:
    for row in rows:
        if row["policy"] == policy:
            return row["horizons"].get(horizon, {}).get("L2")
    return None


def findings(results: dict[str, list[dict]]) -> list[str]:
    """Plain statements of where AutoTraces does and does not beat the baselines (T = 10)."""
    lines = []
    for test, rows in results.items():
        point = _l2(rows, "autotraces-point")
        for other in ("constant_velocity", "llava-video-text", "act"):
            theirs = _l2(rows, other)
            if point is None or theirs is None:
                continue
            verdict = "beats" if point < theirs else "does NOT beat"
            lines.append(
                f"- {test}: AutoTraces `point` (L2@10 = {point:.3f} m) {verdict} {other} ({theirs:.3f} m)."
            )
        for row in rows:
            if row["policy"] in ("autotraces-point", "llava-video-text"):
                accuracy = ", ".join(f"T={h}: {v['IEAcc']:.0%}" for h, v in row["horizons"].items())
                tokens = ", ".join(f"T={h}: {v['TPR']:.1f}" for h, v in row["horizons"].items())
                lines.append(f"- {test}: {row['policy']} IEAcc {accuracy}; tokens per response {tokens}.")
    return lines


def write_report(
    cfg: DemoConfig, scale: DemoScale, suite: BenchmarkConfig, results: dict, timings: dict
) -> Path:
    bench = Path(suite.output_dir)
    lines = [
        "# AutoTraces demo report",
        "",
        f"Backbone `{scale.backbone}`; stage 1 {scale.stage1_steps} steps, stage 2 {scale.stage2_steps} "
        f"steps, text baseline {scale.text_steps} steps (peak learning rate {scale.learning_rate:g}, "
        "batch 2), "
        f"ACT {scale.act_steps} steps (batch 8); "
        f"{scale.train_episodes} training episodes of the {TRAIN_FAMILIES} scene families; evaluation on "
        f"up to {scale.eval_samples} samples of a held-out split and of the held-out `{HELD_OUT_FAMILY}` "
        "family.",
        "",
        "## What the numbers show",
        "",
        *findings(results),
        "",
        "These are short CPU runs on a synthetic world: they show the pipeline end to end and how the "
        "methods compare at this budget, not the paper's results on SCAND.",
        "",
    ]
    if cfg.quick:
        lines += ["**Quick mode**: tiny random backbone and a few steps; the numbers are meaningless.", ""]
    for test in results:
        table = (bench / test / "metrics.md").read_text().split("\n", 3)[-1]
        lines += [
            f"## {test}",
            "",
            table,
            "",
            f"![cases]({bench.name}/{test}/cases.png)",
            "",
            f"![L2 against horizon]({bench.name}/{test}/l2_vs_horizon.png)",
            "",
        ]
    lines += ["## Time per stage", "", "| stage | seconds |", "|---|---|"]
    lines += [f"| {name} | {seconds:.0f} |" for name, seconds in timings.items()]
    report = cfg.output_dir / "report.md"
    report.write_text("\n".join(lines) + "\n")
    (cfg.output_dir / "report.json").write_text(
        json.dumps({"results": results, "timings_s": timings}, indent=2)
    )
    return report


@draccus.wrap()
def main(cfg: DemoConfig) -> None:
    run(cfg)


if __name__ == "__main__":
    main()
