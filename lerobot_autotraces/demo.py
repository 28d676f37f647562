"""`autotraces-demo`: the whole product on a laptop CPU, offline, with a report to look at.

    autotraces-demo --output_dir=outputs/demo            # SmolLM2-135M backbone, under 20 min on 2 cores
    autotraces-demo --output_dir=outputs/demo --quick=true  # tiny backbone, a few steps (CI)

Synthetic world (SCAND-style ROS1 bags) -> autotraces-convert -> autotraces-annotate (offline
geometric rationales) -> stage 1 -> stage 2 (stock lerobot-train) -> the text baseline, ACT and
constant velocity -> autotraces-eval on a held-out split and a held-out scene family -> a few closed-loop
episodes of each trained family and of the held-out one in the social-navigation environment -> report.md.
Every stage is skipped when its output is already there, so a rerun resumes.
"""

import json
import logging
import time
from dataclasses import dataclass, replace
from pathlib import Path

from .cli import command
from .configuration_demo import DemoConfig
from .suites.benchmark import run_benchmark
from .suites.claims import ClaimSpec
from .suites.closed_loop_suite import ClosedLoopSpec
from .suites.configuration_suite import BenchmarkConfig, MethodSpec
from .utils.compute_kernels import describe_kernels, restart_with_portable_kernels
from .world.configuration_synthetic import SyntheticDataSpec

logger = logging.getLogger(__name__)

TRAIN_FAMILIES = "corridor,plaza,street"
HELD_OUT_FAMILY = "office"


@dataclass(frozen=True)
class DemoScale:
    """How big each stage is (the full demo's goal is 20 minutes on 2 CPU cores; BENCHMARKS.md says where
    it stands)."""

    backbone: str
    train_episodes: int
    held_out_episodes: int
    stage1_steps: int
    stage2_steps: int
    text_steps: int
    act_steps: int
    video_frames: int
    eval_samples: int
    # Of those, samples predicted again with the camera, history or goal withheld (the input sensitivity):
    # each costs four more predictions, the text baseline's most of all.
    sensitivity_samples: int
    # Peak learning rate of every AutoTraces run (the paper's 2e-5 / 2e-4 need far more steps).
    learning_rate: float
    # Closed loop: seeded episodes of the held-out family and each one's time limit (s).
    closed_loop_episodes: int
    closed_loop_time_s: float
    # Closed loop: seeded episodes of each trained family.
    closed_loop_trained_episodes: int


# Meant for 20 minutes on 2 cores; measured at 24 min on this project's 2-core machine, 44 % of it the
# `text` baseline (history and answers written as digits): its 40 steps took 3.3 min against 5.0 min for
# stage 1 + stage 2, its evaluation 7.2 min (BENCHMARKS.md, "Demo stages"). The world, its splits and the
# budget are those of configs/benchmark/demo_validation.yaml, where the stage-2 recipe was chosen, with the
# random vision tower (`smollm2-scratch`) that recipe was chosen and measured with; the world-pretrained one
# is compared with it on validation first (configs/benchmark/perception_validation.yaml). The input
# sensitivity is measured on 8 of the 24 samples: on all 24 it was the evaluation's largest cost, four more
# predictions of every sample at every T (BENCHMARKS.md, "Where the evaluation's time goes").
FULL = DemoScale("smollm2-scratch", 14, 3, 16, 100, 40, 100, 4, 24, 8, 1e-3, 4, 120.0, 2)
QUICK = DemoScale("tiny", 4, 2, 2, 4, 2, 4, 2, 8, 8, 1e-3, 2, 4.0, 1)
# Closed loop in the demo: `point` and ACT re-plan every 5 s beside the references, on each trained family
# (2 episodes each) and the held-out one (4). The text baseline
# writes ~140 tokens per re-plan (minutes per episode on a CPU); it runs closed-loop in synthetic_cpu.
CLOSED_LOOP_METHODS = ["autotraces-point", "act"]
CLOSED_LOOP_REPLAN_STEPS = 5

# Stage 2 on a short budget, chosen on the validation split (configs/benchmark/demo_validation.yaml): the
# parts that start untrained (new token rows, text head, point modules) learn faster and the L1 term is
# scaled down; without this the model wrote 10 points whatever T was asked (IEAcc 0 at T = 5 and 8), with
# L2 within noise. Raw metres, normalised coordinates and increments were within noise of each other. The
# text baseline was offered the same text-head boost and is worse with it (L2 +0.57 m at T = 5, interval
# excluding zero), so it trains without it.
# The text baseline's peak rate, chosen on validation among 3e-4, 1e-3 and 3e-3 (lowest L2 at every T,
# interval excluding zero at T = 10 against 1e-3); for `point`, 1e-3 was within noise of 3e-4 and better
# than 3e-3 on average.
TEXT_LEARNING_RATE = 3e-4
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


def _autotraces_args(scale: DemoScale, steps: int, learning_rate: float | None = None) -> list[str]:
    return [
        *_lerobot_args(steps, batch_size=2),
        f"--policy.optimizer_lr={learning_rate or scale.learning_rate}",
        f"--policy.backbone={scale.backbone}",
        f"--policy.video_frames={scale.video_frames}",
    ]


def demo_suite(cfg: DemoConfig, scale: DemoScale) -> BenchmarkConfig:
    """The demo as a benchmark suite: synthetic data, stage 1 -> stage 2, baselines, claims."""
    stage1 = MethodSpec(
        name="autotraces-stage1",
        evaluate=False,
        train_args=[
            "--policy.type=autotraces",
            "--policy.stage=1",
            *_autotraces_args(scale, scale.stage1_steps),
        ],
    )
    methods = [
        stage1,
        MethodSpec(
            name="autotraces-point",
            train_args=[
                "--policy.path={checkpoint:autotraces-stage1}",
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
                *_autotraces_args(scale, scale.text_steps, TEXT_LEARNING_RATE),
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
        MethodSpec(name="goal_line", baseline="goal_line"),
    ]
    others = ("llava-video-text", "act", "constant_velocity")
    return BenchmarkConfig(
        name="demo",
        synthetic=SyntheticDataSpec(
            families=TRAIN_FAMILIES,
            episodes=scale.train_episodes,
            held_out_family=HELD_OUT_FAMILY,
            held_out_episodes=scale.held_out_episodes,
            test_fraction=0.25,
            val_fraction=0.15,
            seed=cfg.seed,
            workers=cfg.workers,
        ),
        methods=methods,
        claims=[
            ClaimSpec(better="autotraces-point", worse=other, source="paper Table 1") for other in others
        ],
        output_dir=str(cfg.output_dir),
        max_samples=scale.eval_samples,
        sensitivity_samples=scale.sensitivity_samples,
        # One batch per horizon: a cached decoding step costs about the same for 1 or 24 samples on CPU; the
        # sensitivity pass predicts its samples and their three withheld copies in one batch too.
        batch_size=max(scale.eval_samples, 4 * scale.sensitivity_samples),
        closed_loop=ClosedLoopSpec(
            # None: the trained families (TRAIN_FAMILIES) and the held-out one, each its own block of seeds.
            tasks=None,
            episodes=scale.closed_loop_episodes,
            trained_episodes=scale.closed_loop_trained_episodes,
            episode_time_s=scale.closed_loop_time_s,
            batch_size=scale.closed_loop_episodes,
            n_action_steps=CLOSED_LOOP_REPLAN_STEPS,
            methods=CLOSED_LOOP_METHODS,
        ),
    )


def run(cfg: DemoConfig) -> Path:
    """Run every stage (resuming finished ones) and write OUT/report.md."""
    scale = QUICK if cfg.quick else FULL
    if cfg.max_samples is not None:
        if cfg.max_samples < 1:
            raise ValueError(f"--max_samples must be >= 1, not {cfg.max_samples}")
        scale = replace(scale, eval_samples=cfg.max_samples)
    cfg.output_dir.mkdir(parents=True, exist_ok=True)
    suite = demo_suite(cfg, scale)
    start = time.perf_counter()
    results = run_benchmark(suite)
    seconds = time.perf_counter() - start
    report = write_report(cfg, scale, suite, results, seconds)
    logger.info("Done in %d min %d s. Report: %s", seconds // 60, seconds % 60, report.resolve())
    return report


def _interval(value: float | None, ci: list[float] | None) -> str:
    if value is None:
        return "-"
    return f"{value:.3f}" if ci is None else f"{value:.3f} [{ci[0]:.3f}, {ci[1]:.3f}]"


def findings(results: dict[str, list[dict]], claims: dict[str, list[dict]]) -> list[str]:
    """What the claims' paired intervals say at each horizon, then IEAcc and tokens of the generators."""
    lines = []
    for test, checked in claims.items():
        for claim in checked:
            for h, d in sorted(claim["horizons"].items(), key=lambda kv: int(kv[0])):
                ci = d["difference_ci"]
                interval = "" if ci is None else f" [{ci[0]:+.3f}, {ci[1]:+.3f}]"
                lines.append(
                    f"- {test}, T={h}: `{claim['better']}` beats `{claim['worse']}` on {claim['metric']}: "
                    f"**{d['claim']}** (paired difference {d['difference']:+.3f} m{interval}, "
                    f"n = {d['n']} samples from {d['n_recordings']} recordings)."
                )
    for test, rows in results.items():
        for row in rows:
            if row["policy"] in ("autotraces-point", "llava-video-text"):
                accuracy = ", ".join(
                    f"T={h}: {_interval(v['IEAcc'], v.get('IEAcc_ci'))}" for h, v in row["horizons"].items()
                )
                tokens = ", ".join(f"T={h}: {v['TPR']:.1f}" for h, v in row["horizons"].items())
                lines.append(f"- {test}: {row['policy']} IEAcc {accuracy}; tokens per response {tokens}.")
    return lines


def closed_loop_findings(summary: dict) -> list[str]:
    """Per family, how many episodes each policy and reference ended at the goal, and first whether
    `autotraces-point` reached it in any episode of a trained family."""

    def reached(result: dict) -> tuple[int, int]:
        success = result["metrics"]["success"]
        return round((success["mean"] or 0.0) * success["n"]), success["n"]

    tasks = summary["tasks"]
    trained = [t for t in tasks if t in summary["trained_families"]]
    point = [reached(tasks[t]["autotraces-point"]) for t in trained if "autotraces-point" in tasks[t]]
    goals, episodes = sum(k for k, _ in point), sum(n for _, n in point)
    lines = [
        f"- Closed loop: `autotraces-point` reached the goal in {goals} of {episodes} episodes of the "
        f"trained families{'' if goals else ' (in none)'}."
    ]
    for task, results in tasks.items():
        kind = "trained on" if task in trained else "held out"
        counts = ", ".join("`{}` {} of {}".format(name, *reached(r)) for name, r in results.items())
        lines.append(f"- Closed loop, `{task}` ({kind}): episodes ending at the goal: {counts}.")
    return lines


def write_report(
    cfg: DemoConfig, scale: DemoScale, suite: BenchmarkConfig, results: dict, seconds: float
) -> Path:
    out = Path(suite.output_dir)
    summary = json.loads((out / "benchmark.json").read_text())
    claims = summary["claims"]
    lines = [
        "# AutoTraces demo report",
        "",
        f"Backbone `{scale.backbone}`; stage 1 {scale.stage1_steps} steps, stage 2 {scale.stage2_steps} "
        f"steps (peak learning rate {scale.learning_rate:g}), text baseline {scale.text_steps} steps "
        f"(peak learning rate {TEXT_LEARNING_RATE:g}; batch 2 for both), "
        f"ACT {scale.act_steps} steps (batch 8); "
        f"{scale.train_episodes} recordings of the {TRAIN_FAMILIES} scene families (split train / val / "
        f"test by recording); evaluation on up to {scale.eval_samples} samples of the held-out split and "
        f"of the held-out `{HELD_OUT_FAMILY}` family. Intervals are 95 % bootstrap intervals over "
        "recordings; a method beats another only where the paired interval excludes zero.",
        "",
        "## What the numbers show",
        "",
        *findings(results, claims),
        *closed_loop_findings(summary["closed_loop"]),
        "",
        "These are short CPU runs on a synthetic world: they show the pipeline end to end and how the "
        "methods compare at this budget, not the paper's results on SCAND.",
        "",
        describe_kernels(summary["compute_kernels"]),
        "",
    ]
    if cfg.quick:
        lines += ["**Quick mode**: tiny random backbone and a few steps; the numbers are meaningless.", ""]
    for test in results:
        table = (out / test / "metrics.md").read_text().split("\n", 3)[-1]
        lines += [
            f"## {test}",
            "",
            table,
            "",
            f"![cases]({test}/cases.png)",
            "",
            f"![L2 against horizon]({test}/l2_vs_horizon.png)",
            "",
        ]
    # The suite's closed-loop report, its family sections one level below this one's.
    closed_loop = (out / "closed_loop" / "closed_loop.md").read_text().split("\n", 1)[-1]
    closed_loop = closed_loop.replace("\n## ", "\n### ")
    trained = ", ".join(f"`{t}`" for t in TRAIN_FAMILIES.split(","))
    lines += [
        "## Closed loop on the trained families and the held-out one",
        "",
        f"{scale.closed_loop_trained_episodes} seeded episodes per method of each trained family ({trained}) "
        f"and {scale.closed_loop_episodes} of the held-out `{HELD_OUT_FAMILY}` (too few to separate most "
        f"methods: read the intervals); policies re-plan every {CLOSED_LOOP_REPLAN_STEPS} steps. `expert` is "
        "the world's own planner, an upper bound.",
        closed_loop,
        f"![rollouts](closed_loop/{HELD_OUT_FAMILY}/autotraces-point/rollouts.png)",
        "",
    ]
    lines += [f"Wall-clock: {seconds:.0f} s for the stages this run did (finished ones are skipped)."]
    report = cfg.output_dir / "report.md"
    report.write_text("\n".join(lines) + "\n")
    (cfg.output_dir / "report.json").write_text(
        json.dumps(
            {"results": results, "claims": claims, "closed_loop": summary["closed_loop"], "seconds": seconds},
            indent=2,
        )
    )
    return report


@command("autotraces-demo", bad_input=(ValueError,))
def main(cfg: DemoConfig) -> None:
    if cfg.portable_kernels:  # README's numbers on any x86-64 machine with AVX2
        restart_with_portable_kernels()
    run(cfg)


if __name__ == "__main__":
    main()
