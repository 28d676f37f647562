"""What perfect perception allows: the history-and-goal MLP also fed what the simulator knows at each frame.

The state ceiling bounds what history and goal predict; this one adds, per frame, what the renderer knows of
the scene in view (the free distance along `COLUMNS` rays across the frame and whether a person ends each)
and the nearest people around the robot (position and velocity in the robot's frame). Fitted on the same
train recordings and kept at its best validation point, it bounds what a policy that perceived the scene
perfectly could predict: a learned method's gap to it is what better perception could still buy.

Only recordings of `autotraces-world` have this: each dataset episode names its bag in
`meta/episode_sources.jsonl`, the bag's folder holds the world manifest (scene family, seed, settings), and
the episode is simulated again (deterministic for its scene) and checked against the manifest's outcome.
"""

from __future__ import annotations

import json
import logging
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from lerobot.datasets.lerobot_dataset import LeRobotDataset

from ..backbones.world_vision import visible_column_angles
from ..dataset_contract import EPISODE_SOURCES, IMAGE_SHAPE, read_episode_sources
from ..eval.configuration_eval import DatasetRef
from ..eval.metrics import EvalError
from ..eval.predictors import HorizonPrediction, Predictor
from ..world.export import MANIFEST, bag_start_s
from ..world.recovery import RecoverySettings
from ..world.scenes import make_scene
from ..world.simulate import Episode, SimulationSettings, SimulationStart, simulate
from .ceiling_fit import (
    CeilingFitConfig,
    SavedCeiling,
    StateMLP,
    ceiling_predictions,
    fit_state_mlp,
    future_pairs,
)
from .privileged_perception import PERCEPTION_WIDTH, perception

logger = logging.getLogger(__name__)

# The suite baseline name (`baseline: privileged_ceiling`).
PRIVILEGED = "privileged_ceiling"


def _manifest_entry(path: Path) -> tuple[dict, dict]:
    """(world manifest, the recording's entry) of a bag written by autotraces-world."""
    manifest_path = path.parent / MANIFEST
    if not manifest_path.is_file():
        raise EvalError(
            f"{path} has no {MANIFEST} beside it: the privileged ceiling needs recordings of "
            "autotraces-world (run from the folder the conversion ran in, so the recorded paths resolve)."
        )
    manifest = json.loads(manifest_path.read_text())
    if manifest.get("format") != "scand":
        raise EvalError(f"{manifest_path}: the privileged ceiling reads SCAND-format worlds only.")
    for entry in manifest.get("files", []):
        if entry.get("file") == path.name:
            return manifest, entry
    raise EvalError(f"{manifest_path} does not list {path.name}.")


def replayed_episode(path: Path) -> tuple[Episode, dict]:
    """The recording's episode simulated again, checked against the outcome its manifest recorded."""
    manifest, entry = _manifest_entry(path)
    recovery = RecoverySettings(**entry["recovery"]) if "recovery" in entry else RecoverySettings()
    settings = SimulationSettings(max_duration_s=manifest.get("max_duration_s", 120.0), recovery=recovery)
    start = SimulationStart.from_json(entry["takeover"]["start"]) if "takeover" in entry else None
    episode = simulate(make_scene(entry["family"], int(entry["scene_seed"])), settings, start)
    replay = episode.summary()
    for key, value in replay.items():  # the outcome: duration, path, contacts, closest approaches
        recorded = entry.get(key)
        numbers = isinstance(value, float) and isinstance(recorded, float)
        if value != recorded and not (numbers and math.isclose(value, recorded, abs_tol=1e-3)):
            raise EvalError(
                f"Simulating {path.name} again gives {key} {value}, not the recorded {recorded}: the "
                "world's code or settings changed since it was written; generate the world again."
            )
    return episode, entry


def episode_perception(episode: Episode, step: int, angles: np.ndarray) -> np.ndarray:
    """`perception` at one simulation step of a recorded episode (people's velocity: their last step)."""
    people = episode.pedestrians[step]
    before = episode.pedestrians[max(step - 1, 0)]
    velocities = (people - before) / episode.dt_s if step else np.zeros_like(people)
    return perception(episode.scene, episode.robot[step], people, velocities, episode.radii, angles)


@dataclass
class FrameStep:
    """Where a dataset frame was recorded: its recording and the simulation step of its image."""

    path: str
    step: int


def frame_steps(root: str, repo_id: str) -> dict[int, FrameStep]:
    """Every dataset frame (by `index`) mapped to its recording's simulation step, through the episode's
    start time in `meta/episode_sources.jsonl` and the frame's place in the episode."""
    dataset = LeRobotDataset(repo_id, root=root)
    columns = ["index", "episode_index", "frame_index"]
    table = dataset.hf_dataset.select_columns(columns).with_format("numpy")[:]
    entries = read_episode_sources(root)
    if entries is None:
        raise EvalError(f"{root} has no {EPISODE_SOURCES}: it names no recording to simulate again.")
    sources = {s["episode_index"]: s for s in entries}
    clocks: dict[str, tuple[float, float]] = {}  # per recording: ROS time of step 0, steps per second
    steps = {}
    for index, episode_index, frame in zip(*(table[c] for c in columns), strict=True):
        source = sources[int(episode_index)]
        path = source["path"]
        if path not in clocks:
            entry = _manifest_entry(Path(path))[1]
            clocks[path] = bag_start_s(int(entry["episode_index"])), float(entry["odometry_fps"])
        start, rate = clocks[path]
        time = source["start_s"] + int(frame) / dataset.fps - start
        steps[int(index)] = FrameStep(path, int(round(time * rate)))
    return steps


def privileged_features(root: str, repo_id: str) -> dict[int, np.ndarray]:
    """Every frame's perception, by dataset `index`, from the world recordings its episodes were cut from."""
    steps = frame_steps(root, repo_id)
    replays: dict[str, tuple[Episode, np.ndarray]] = {}
    features = {}
    for index, where in steps.items():
        if where.path not in replays:
            episode, entry = replayed_episode(Path(where.path))
            replays[where.path] = episode, visible_column_angles("scand", entry["robot"], IMAGE_SHAPE[1])
        episode, angles = replays[where.path]
        if where.step >= len(episode.robot):
            raise EvalError(f"{root}: frame {index} lies after the end of {where.path}'s simulated episode.")
        features[index] = episode_perception(episode, where.step, angles)
    logger.info("perception of %d frames from %d recordings of %s", len(features), len(replays), root)
    return features


def privileged_pairs(ref: DatasetRef, horizon: int) -> tuple[np.ndarray, np.ndarray]:
    states, futures, indices = future_pairs(ref.root, ref.repo_id, horizon)
    features = privileged_features(ref.root, ref.repo_id)
    return np.concatenate([states, np.stack([features[int(i)] for i in indices])], 1), futures


class PrivilegedCeilingPredictor(Predictor):
    """The fitted MLP on one dataset: reads `observation.state` and the simulator's perception of the frame
    (looked up by the sample's dataset `index`, so withholding the camera does not move it)."""

    reads_frame_index = True

    def __init__(self, model: StateMLP, history_length: int, features: dict[int, np.ndarray], name: str):
        self.model, self.name, self.features = model, name, features
        self.history_length = history_length
        self.state_width = 2 * history_length + 2

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        seen = np.stack([self.features[int(i)] for i in batch["index"]])
        return ceiling_predictions(self.model, batch, horizons, perception=seen)


def fit_privileged_ceiling(
    train: DatasetRef, validation: DatasetRef, horizon: int, cfg: CeilingFitConfig, name: str = PRIVILEGED
) -> SavedCeiling:
    """Fit on `train`'s states and perception; keep the best `validation` point (L2 at `horizon`)."""
    train_pairs, val_pairs = privileged_pairs(train, horizon), privileged_pairs(validation, horizon)
    if val_pairs[0].shape[1] != train_pairs[0].shape[1]:
        raise EvalError(f"{train.root} and {validation.root} hold states of other widths.")
    model, curve = fit_state_mlp(train_pairs, val_pairs, cfg)
    width = train_pairs[0].shape[1] - PERCEPTION_WIDTH
    fit = {
        "train_samples": len(train_pairs[0]),
        "validation_samples": len(val_pairs[0]),
        "perception_width": PERCEPTION_WIDTH,
        "fit": asdict(cfg),
        "curve": curve,
    }
    return SavedCeiling(model, (width - 2) // 2, True, name, fit)
