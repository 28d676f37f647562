"""Do expert labels on the states a policy visits (DAgger) make the ceilings drive?

Both ceilings are first fitted on the world's recordings (the expert's own states). Each round then lets
the last fitted ceiling drive episodes of the trained families on collection seeds, labels every state it
visits with the future the world's planner would drive from there (`SocialNavEnv.expert_future`, run on a
copy of the episode), adds those samples to the recordings and fits again (Ross et al., "A Reduction of
Imitation Learning and Structured Prediction to No-Regret Online Learning", AISTATS 2011). Every round's
ceiling drives the same validation seeds (5000 on, as the suites' closed-loop learning curves); the
collection seeds (20000 on) are disjoint from them and from every recording's.

    python benchmarks/dagger_ceilings.py --data=outputs/recovery_ceilings/data/plain \
        --kinds=privileged,state --output_dir=outputs/dagger_ceilings

With `--labels=takeover` the labels are the product's instead: each round `autotraces-takeover` lets the
last ceiling drive 48 corpus scenes on collection seeds, the world's planner takes over (2-20 s in, or 2 s
before a crash) and drives on, and the recordings, converted by `autotraces-convert`, are added to the
training recordings; what a VLM would train on, judged by the ceiling that reads the same samples.
`--takeover_every_s=2 --takeover_recording_s=12` takes over every 2 s of each drive instead, one short
recording each (a label on every other visited state, each with the driver's history).

`--data` is a converted world (its train and val splits, e.g. `recovery_ceilings.py`'s OUT/data/plain).
Writes OUT/dagger_ceilings.json (with takeover labels OUT/dagger_ceilings_takeover[_DRIVER].json),
rewritten after every round, so a stopped run keeps what it measured and resumes from its saved rounds,
and prints a Markdown table.
"""

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from recovery_ceilings import ValidationDrive, drive, episode_success
from tqdm import tqdm

from lerobot_autotraces.ceilings.ceiling_fit import (
    CeilingFitConfig,
    SavedCeiling,
    fit_state_mlp,
    future_pairs,
    is_ceiling,
    load_ceiling,
    save_ceiling,
)
from lerobot_autotraces.ceilings.privileged_ceiling import privileged_pairs
from lerobot_autotraces.ceilings.privileged_perception import PERCEPTION_WIDTH, env_perception
from lerobot_autotraces.cli import command
from lerobot_autotraces.envs import AutoTracesSocialNavEnv, SocialNavEnv
from lerobot_autotraces.eval.closed_loop import task_list
from lerobot_autotraces.eval.closed_loop_drivers import CeilingDriver
from lerobot_autotraces.eval.configuration_eval import DatasetRef
from lerobot_autotraces.eval.metrics import paired_difference
from lerobot_autotraces.utils.jsonl_log import write_atomic
from lerobot_autotraces.world.configuration_world import TakeoverConfig
from lerobot_autotraces.world.export import MANIFEST
from lerobot_autotraces.world.scenes import corpus_scene_seed
from lerobot_autotraces.world.synthetic_data import convert_world
from lerobot_autotraces.world.takeover_recordings import record_takeovers

KINDS = ("state", "privileged")
LABELS = ("states", "takeover")
# The reference every round is paired with (it needs no training and sees no obstacle).
REFERENCE = "straight_to_goal"


def recorded_pairs(data: Path, kind: str, split: str, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    ref = DatasetRef(root=str(data / split), repo_id=f"x/{split}")
    if kind == "privileged":
        return privileged_pairs(ref, horizon)
    return future_pairs(ref.root, ref.repo_id, horizon)[:2]


def collect(
    folder: Path, history: int, seeds: list[tuple[str, int]], horizon: int, max_steps: int
) -> tuple[np.ndarray, ...]:
    """(inputs, expert futures) of every state the ceiling in `folder` (reading `history` past waypoints)
    drives into on `seeds`."""
    driver = CeilingDriver(folder, history)
    inputs, futures = [], []
    for family, seed in tqdm(seeds, desc=f"DAgger states ({driver.name})", unit="episode"):
        env = SocialNavEnv(**AutoTracesSocialNavEnv(task=family, history_length=history).gym_kwargs)
        observation, _ = env.reset(seed=seed)
        for _ in range(max_steps):
            future = env.expert_future(horizon)
            if future is None:
                break
            state = observation["agent_pos"].astype(np.float32)
            if driver.ceiling.privileged:
                state = np.concatenate([state, env_perception(env)])
            inputs.append(state)
            futures.append(future)
            batch = {"agent_pos": observation["agent_pos"][None]}
            observation, _, terminated, truncated, _ = env.step(driver.act(batch, [env])[0])
            if terminated or truncated:
                break
    return np.stack(inputs), np.stack(futures)


def takeover_samples(
    folder: Path, driver: Path | str, kind: str, history: int, families: str, seed: int, args
):
    """(inputs, futures) of the takeover recordings `driver` leads into, written and converted in
    `folder` (each step skipped when complete)."""
    raw = folder / "raw"
    if not (raw / MANIFEST).is_file():
        record_takeovers(
            TakeoverConfig(
                output_dir=raw,
                episodes=args.collect_episodes,
                families=families,
                seed=seed,
                workers=2,
                driver=str(driver),
                history_length=history,
                lead_in_s=args.takeover_lead_in_s,
                takeover_every_s=args.takeover_every_s,
                takeover_max_s=args.takeover_max_s,
                max_duration_s=args.takeover_recording_s,
                image_size=args.takeover_image_size,
                overwrite=True,
            )
        )
    splits = {"test_fraction": 0.0, "val_fraction": 0.0}
    convert_world(raw, folder / "data", f"takeover/{folder.name}", seed, 2, **splits)
    return recorded_pairs(folder / "data", kind, "train", args.horizon)


@dataclass
class DaggerCeilingsConfig:
    # A converted world with train/ and val/ splits (its raw recordings where it recorded them).
    data: str = "outputs/recovery_ceilings/data/plain"
    # DAgger rounds after the recordings-only fit.
    rounds: int = 4
    # Collection episodes per round, the trained families taken in turn.
    collect_episodes: int = 48
    # First collection seed (disjoint from the recordings' and the validation seeds; checked).
    collect_seed: int = 20000
    # Most states labelled per collection episode.
    max_steps: int = 60
    # Ceilings to run (comma-separated): state, privileged.
    kinds: str = "state,privileged"
    # Labels: states (expert_future on every visited state) or takeover (autotraces-takeover recordings;
    # the round's corpus seed is collect_seed + round).
    labels: str = "states"
    # Per-state labels with the history of every labelled state replaced by a standstill, as a recording's
    # first frames have it (an ablation: the same visited states, cached by the plain run).
    standstill_history: bool = False
    # Takeover labels: who drives before the expert takes over, `last` (the last round's ceiling: DAgger)
    # or a reference (straight_to_goal, constant_velocity: new scenes, the same driver, every round).
    takeover_driver: str = "last"
    # Takeover labels: the driver's last seconds written ahead of each recording as its first frames'
    # history (autotraces-takeover --lead_in_s; 0 = none, a standstill history).
    takeover_lead_in_s: float = 10.0
    # Takeover labels: a takeover every this many seconds of each drive, one recording each
    # (autotraces-takeover --takeover_every_s; 0 = one takeover per drive) ...
    takeover_every_s: float = 0.0
    # ... each recording this long at most (s; autotraces-takeover --max_duration_s).
    takeover_recording_s: float = 120.0
    # Takeover labels: the latest takeover time (s; autotraces-takeover --takeover_max_s).
    takeover_max_s: float = 20.0
    # Takeover recordings' image size (the ceilings read no image: a smaller one only renders faster).
    takeover_image_size: str = "1280x720"
    # The recordings' corpus seed (the collection seeds are checked against its scenes' seeds) ...
    world_seed: int = 0
    # ... and its number of recordings.
    recordings: int = 56
    # Waypoints predicted (T).
    horizon: int = 10
    # Where every round's ceiling drives (its tasks are the trained families collected on).
    drive: ValidationDrive = field(default_factory=ValidationDrive)
    # Folder of the rounds' ceilings, states, closed-loop runs and dagger_ceilings.json.
    output_dir: str = "outputs/dagger_ceilings"


@command("dagger_ceilings", bad_input=(ValueError,))
def main(args: DaggerCeilingsConfig) -> None:
    out, data, families = Path(args.output_dir), Path(args.data), task_list(args.drive.tasks)
    kinds = args.kinds.split(",")
    unknown = [kind for kind in kinds if kind not in KINDS]
    if unknown:
        raise ValueError(f"--kinds: unknown {unknown}; choose from {', '.join(KINDS)}")
    if args.labels not in LABELS:
        raise ValueError(f"--labels={args.labels}: choose from {', '.join(LABELS)}")
    if args.standstill_history and args.labels != "states":
        raise ValueError("--standstill_history=true ablates per-state labels: it needs --labels=states")
    recorded = {corpus_scene_seed(args.world_seed, k) for k in range(args.recordings)}
    validation = {args.drive.seed + k for k in range(args.drive.episodes * len(families))}
    rows: list[dict] = []
    drive(out / "closed" / REFERENCE, args.drive, baseline=REFERENCE)
    reference = episode_success(out / "closed" / REFERENCE, families)
    takeover = args.labels == "takeover"
    for kind in kinds:
        train, val = (recorded_pairs(data, kind, split, args.horizon) for split in ("train", "val"))
        history = (train[0].shape[1] - (PERCEPTION_WIDTH if kind == "privileged" else 0) - 2) // 2
        added = (np.zeros((0, train[0].shape[1]), np.float32), np.zeros((0, args.horizon, 2), np.float32))
        method = kind
        if takeover:
            method += "_takeover" if args.takeover_driver == "last" else f"_takeover_{args.takeover_driver}"
            method += f"_lead_{args.takeover_lead_in_s:g}s" if args.takeover_lead_in_s else ""
            method += f"_every_{args.takeover_every_s:g}s" if args.takeover_every_s else ""
        elif args.standstill_history:
            method += "_standstill"
        for round_ in range(args.rounds + 1):
            # Round 0 (the recordings only) is the same fit whichever labels follow.
            folder = out / (method if round_ else kind) / f"round_{round_}"
            last = out / (method if round_ > 1 else kind) / f"round_{round_ - 1}"
            if round_ and takeover:  # the last round's ceiling drives, the expert takes over and records
                seed = args.collect_seed + round_
                scenes = {corpus_scene_seed(seed, k) for k in range(args.collect_episodes)}
                if scenes & (recorded | validation):
                    raise ValueError(f"takeover corpus seed {seed} draws recording or validation scenes")
                driver = last if args.takeover_driver == "last" else args.takeover_driver
                new = takeover_samples(
                    out / method / f"takeover_{round_}", driver, kind, history, args.drive.tasks, seed, args
                )
                added = (np.concatenate([added[0], new[0]]), np.concatenate([added[1], new[1]]))
            elif round_:  # the last round's ceiling drives, the expert labels what it visits
                start = args.collect_seed + (round_ - 1) * args.collect_episodes
                seeds = [(families[k % len(families)], start + k) for k in range(args.collect_episodes)]
                clash = {s for _, s in seeds} & (recorded | validation)
                if clash:
                    raise ValueError(f"collection seeds {sorted(clash)} are recording or validation seeds")
                cache = out / kind / f"states_{round_}.npz"
                if not cache.is_file():
                    states, futures = collect(last, history, seeds, args.horizon, args.max_steps)
                    np.savez(cache, states=states, futures=futures)
                new = np.load(cache)
                states = new["states"].copy()
                if args.standstill_history:  # every past waypoint where the robot is: (0, 0) in its frame
                    states[:, : 2 * history] = 0.0
                added = (np.concatenate([added[0], states]), np.concatenate([added[1], new["futures"]]))
            if not is_ceiling(folder):
                pairs = (np.concatenate([train[0], added[0]]), np.concatenate([train[1], added[1]]))
                model, curve = fit_state_mlp(pairs, val, CeilingFitConfig())
                fit = {"train_samples": len(pairs[0]), "dagger_samples": len(added[0]), "curve": curve}
                name = f"{method}_dagger_{round_}" if round_ else f"{kind}_dagger_0"
                save_ceiling(folder, SavedCeiling(model, history, kind == "privileged", name, fit))
            fit = load_ceiling(folder).fit
            closed = out / "closed" / (method if round_ else kind) / f"round_{round_}"
            drive(closed, args.drive, policy=str(folder))
            success = episode_success(closed, families)
            best = min(fit["curve"], key=lambda point: point["val_L2"])
            row = {
                "ceiling": method,
                "round": round_,
                "dagger_samples": fit["dagger_samples"],
                "val_L2": best["val_L2"],
                "success": float(success.mean()),
            }
            base = episode_success(out / "closed" / kind / "round_0", families)
            for name, other in (("minus_round_0", base), (f"minus_{REFERENCE}", reference)):
                d = paired_difference(success, other, np.arange(len(other)), lower_is_better=False)
                row[name] = {"mean": d.mean, "ci": d.ci}
            rows.append(row)
            print(json.dumps(row), flush=True)
            report = out / f"dagger_ceilings{method[len(kind) :]}.json"
            write_atomic(report, json.dumps({"settings": asdict(args), "rows": rows}, indent=2))
    print(f"\nClosed loop: {args.drive.episodes} validation episodes per family of {families}")
    print(f"{REFERENCE}: success {reference.mean():.2f}")
    print("| ceiling | round | DAgger samples | val L2@T (m) | success | minus round 0 ", end="")
    print(f"| minus {REFERENCE} |")
    print("|---|---|---|---|---|---|---|")
    for row in rows:
        cells = [row[key] for key in ("minus_round_0", f"minus_{REFERENCE}")]
        paired = " | ".join(f"{d['mean']:+.3f} [{d['ci'][0]:+.3f}, {d['ci'][1]:+.3f}]" for d in cells)
        print(
            f"| {row['ceiling']} | {row['round']} | {row['dagger_samples']} | {row['val_L2']:.3f} "
            f"| {row['success']:.2f} | {paired} |"
        )


if __name__ == "__main__":
    main()
