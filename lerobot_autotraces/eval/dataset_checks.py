"""What autotraces-eval checks of a test dataset before predicting: state layout, history length,
finite values, how far the goal lies, and which recording each episode came from."""

from pathlib import Path

import numpy as np
from lerobot.datasets import LeRobotDataset, LeRobotDatasetMetadata

from ..dataset_contract import (
    ACTION_KEY,
    EPISODE_SOURCES,
    NAVIGATION_METADATA,
    STATE_KEY,
    read_episode_sources,
)
from .metrics import EvalError


def history_length(meta: LeRobotDatasetMetadata) -> int:
    return meta.features[STATE_KEY]["shape"][0] // 2 - 1


def dataset_history(meta: LeRobotDatasetMetadata, navigation: dict | None, root: str) -> int:
    """L from the width of `observation.state`, refused where navigation.json says another L."""
    shape = tuple(meta.features[STATE_KEY]["shape"])
    if len(shape) != 1 or shape[0] < 4 or shape[0] % 2:
        raise EvalError(
            f"{root}: '{STATE_KEY}' has shape {shape}, not (2L+2,) for L past waypoints and a goal."
        )
    history = history_length(meta)
    said = (navigation or {}).get("history_length")
    if said is not None and int(said) != history:
        raise EvalError(
            f"{root}: {NAVIGATION_METADATA} says history_length={said}, but '{STATE_KEY}' holds {shape[0]} "
            f"values (2L+2, so history_length={history}); the dataset contradicts itself."
        )
    return history


def check_method_history(source: str, method: tuple[int | None, int | None], width: int, root: str) -> None:
    """Refuse a method built for another number of past waypoints than the dataset holds (whose
    navigation.json `dataset_history` has already checked against its width).

    A policy reading 2L+2 values of a state laid out for another L takes the goal for a waypoint, and
    nothing downstream notices: the metrics would look valid.
    """
    history, expected_width = method
    if expected_width is not None and expected_width != width:
        raise EvalError(
            f"{source} expects '{STATE_KEY}' of {expected_width} values (history_length={history}), but the "
            f"dataset {root} has '{STATE_KEY}' of {width} values (history_length={width // 2 - 1})."
        )
    if history is not None and history != width // 2 - 1:
        raise EvalError(
            f"{source} has history_length={history}, but the dataset {root} has '{STATE_KEY}' of {width} "
            f"values (history_length={width // 2 - 1})."
        )


def goal_horizon_steps(navigation: dict | None, fps: float) -> int | None:
    """How many steps ahead the dataset's goal lies, from navigation.json (None when it does not say)."""
    if not navigation:
        return None
    if navigation.get("goal_horizon_steps") is not None:
        return int(navigation["goal_horizon_steps"])
    if navigation.get("goal_horizon_s") is not None:
        return int(round(float(navigation["goal_horizon_s"]) * float(navigation.get("fps") or fps)))
    return None


def frames_read(
    episodes: np.ndarray, rows: np.ndarray, deltas: list[int], horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """(state_read, action_read) bool masks over dataset rows: what the samples `rows` read.

    Observations at `rows + deltas` and actions at `rows .. rows + horizon - 1`, clamped to each episode
    the way LeRobot clamps (and pads) a window at an episode's ends.
    """
    n = episodes.size
    change = np.flatnonzero(np.diff(episodes)) + 1
    starts, ends = np.concatenate([[0], change]), np.concatenate([change, [n]]) - 1
    run = np.searchsorted(starts, np.arange(n), side="right") - 1
    first, last = starts[run][rows], ends[run][rows]
    state = np.zeros(n, dtype=bool)
    for d in deltas:
        state[np.clip(rows + d, first, last)] = True
    edges = np.zeros(n + 1, dtype=int)
    np.add.at(edges, rows, 1)
    np.add.at(edges, np.minimum(rows + horizon, last + 1), -1)
    return state, np.cumsum(edges[:-1]) > 0


def read_columns(dataset: LeRobotDataset) -> dict[str, np.ndarray]:
    """Frame index, episode, state and action of every row, read from the table (no images decoded)."""
    columns = dataset.hf_dataset.select_columns(["index", "episode_index", STATE_KEY, ACTION_KEY])
    data = columns.with_format("numpy")[:]
    rows = len(data["index"])
    return {
        "index": np.asarray(data["index"], dtype=int),
        "episode_index": np.asarray(data["episode_index"], dtype=int),
        STATE_KEY: np.asarray(data[STATE_KEY], dtype=float).reshape(rows, -1),
        ACTION_KEY: np.asarray(data[ACTION_KEY], dtype=float).reshape(rows, -1),
    }


def refuse_non_finite(data: dict[str, np.ndarray], rows: np.ndarray, deltas: list[int], horizon: int) -> None:
    """Stop before predicting anything if a state or target the evaluation reads is NaN or inf.

    A NaN target makes L2 NaN (or, averaged away, quietly wrong); naming the frame lets it be fixed.
    """
    read = dict(
        zip((STATE_KEY, ACTION_KEY), frames_read(data["episode_index"], rows, deltas, horizon), strict=True)
    )
    for key, role in ((STATE_KEY, "an observation"), (ACTION_KEY, "a target (composed into the future)")):
        values = data[key]
        bad = np.flatnonzero(read[key] & ~np.isfinite(values).all(axis=1))
        if bad.size:
            row = bad[0]
            shown = [float(v) for v in values[row][~np.isfinite(values[row])][:3]]
            raise EvalError(
                f"'{key}' of dataset frame {data['index'][row]} (episode {data['episode_index'][row]}) holds "
                f"non-finite values {shown}, read as {role} ({bad.size} such frames in all): fix or drop "
                "those frames before evaluating on them."
            )


def recording_clusters(root: str | Path, episodes: np.ndarray) -> tuple[dict[int, str], str, str]:
    """({episode: cluster id}, "recording" or "episode", a note): the unit the bootstrap resamples.

    The converters name each episode's recording in meta/episode_sources.jsonl; episodes cut from one
    recording are correlated, so they are resampled together. Without that file each episode is its own
    cluster, which is honest only if episodes are independent: the note says so in metrics.json.
    """
    sources = {
        e["episode_index"]: str(e["recording"])
        for e in read_episode_sources(root) or []
        if e.get("recording") is not None
    }
    wanted = sorted({int(e) for e in np.asarray(episodes).tolist()})
    missing = [e for e in wanted if e not in sources]
    if not missing:
        return {e: sources[e] for e in wanted}, "recording", f"recordings named in {EPISODE_SOURCES}"
    if sources:
        reason = f"{EPISODE_SOURCES} names no recording for episodes {missing[:5]}"
    else:
        reason = f"no {EPISODE_SOURCES} names the recording of each episode"
    note = (
        f"{reason}: each episode is resampled as its own cluster (episodes cut from one recording are "
        "correlated, so the intervals may be too narrow)"
    )
    return {e: f"episode {e}" for e in wanted}, "episode", note
