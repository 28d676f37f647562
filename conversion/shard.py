"""One recording -> one shard LeRobotDataset (one episode per segment); runs in a worker process."""

import ctypes
import logging
import shutil
import signal
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from lerobot.datasets import LeRobotDataset
from tqdm import tqdm

from lerobot_autotraces.dataset_contract import (
    ACTION_KEY,
    IMAGE_KEY,
    POSE_KEY,
    STATE_KEY,
    contract_features,
    crop_and_resize,
    segment_frames,
)

from .raw_io import one_line
from .recording import Recording, RecordingError
from .resample import SamplingSettings, Timeline, sample

logger = logging.getLogger(__name__)

# Images decoded per load_images call: native frames are large (SCAND: 1280x720), resized at once.
IMAGE_BATCH = 32
# Row of this worker's progress bar (row 0 is the overall bar); set by `init_worker`.
_bar_row = 1
_PR_SET_PDEATHSIG = 1


@dataclass(frozen=True)
class ShardSettings:
    """What every worker needs besides its recording (picklable, for spawned processes)."""

    sampling: SamplingSettings
    # Past waypoints L in observation.state.
    history_length: int
    # Frames between t and its goal.
    goal_steps: int
    # Output image (width, height).
    image_size: tuple[int, int]
    # Frames as video (true) or images.
    use_videos: bool
    # Segments that would write fewer frames are dropped (a segment of K poses writes K-1 frames).
    min_segment_frames: int
    # Task text of every frame.
    task: str


def init_worker(counter: Any) -> None:
    """Give each worker its own progress-bar row, and (Linux) make it exit if the run is killed."""
    global _bar_row
    try:
        ctypes.CDLL(None).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):  # not Linux: an orphaned worker idles until killed
        pass
    with counter.get_lock():
        counter.value += 1
        _bar_row = counter.value


class _Clock:
    """Seconds spent per stage, for the report."""

    def __init__(self) -> None:
        self.seconds = {"decoding": 0.0, "resampling": 0.0, "encoding": 0.0}

    @contextmanager
    def __call__(self, stage: str) -> Iterator[None]:
        start = time.perf_counter()
        try:
            yield
        finally:
            self.seconds[stage] += time.perf_counter() - start


def _decode(
    recording: Recording, timeline: Timeline, slots: list[int], size: tuple[int, int], bar: tqdm
) -> dict[int, np.ndarray]:
    """Cropped, resized images of `slots`; the slots whose image did not decode are left out."""
    images: dict[int, np.ndarray] = {}
    for i in range(0, len(slots), IMAGE_BATCH):
        batch = slots[i : i + IMAGE_BATCH]
        decoded = recording.load_images([int(timeline.image_index[k]) for k in batch])
        if len(decoded) != len(batch):
            raise RecordingError(f"load_images returned {len(decoded)} images for {len(batch)} indices")
        for k, image in zip(batch, decoded, strict=True):
            if image is not None:
                images[k] = crop_and_resize(image, *size)
        bar.update(len(batch))
    return images


def _write(
    root: Path,
    settings: ShardSettings,
    timeline: Timeline,
    segments: list[tuple[int, int]],
    images: dict[int, np.ndarray],
    bar: tqdm,
) -> None:
    width, height = settings.image_size
    dataset = LeRobotDataset.create(
        repo_id=f"shard/{root.name}",
        fps=settings.sampling.fps,
        features=contract_features(settings.history_length, settings.use_videos, (height, width, 3)),
        root=root,
        use_videos=settings.use_videos,
        streaming_encoding=settings.use_videos,  # encode while frames arrive: no PNG round trip
    )
    bar.reset(total=sum(stop - start - 1 for start, stop in segments))
    for start, stop in segments:
        lead = timeline.lead if start == 0 else None  # odometry before the first image: slot 0's history
        states, actions, poses = segment_frames(
            timeline.poses[start:stop], settings.history_length, settings.goal_steps, lead
        )
        for k in range(len(actions)):
            frame = {
                IMAGE_KEY: images[start + k],
                STATE_KEY: states[k],
                ACTION_KEY: actions[k],
                POSE_KEY: poses[k],
                "task": settings.task,
            }
            dataset.add_frame(frame)
        dataset.save_episode()
        bar.update(len(actions))
    dataset.finalize()


def convert_recording(recording: Recording, root: Path, settings: ShardSettings) -> dict[str, Any]:
    """Write `root` (if any segment survives) and return this file's report entry; never raises."""
    clock = _Clock()
    path = getattr(recording, "path", None)
    entry: dict[str, Any] = {"name": recording.name, "path": None if path is None else str(path)}
    bar = tqdm(desc=recording.name[-40:], unit="frame", position=_bar_row, leave=False)
    min_poses = settings.min_segment_frames + 1  # the last pose of a segment is not a frame
    try:
        with clock("decoding"):
            streams = recording.read_streams()
        with clock("resampling"):
            try:
                timeline = sample(streams, settings.sampling)
            except RecordingError as err:  # the sampler's reasons do not know the file
                raise RecordingError(f"{path or recording.name}: {err}") from err
            candidates = timeline.segments(min_poses)
        # Only frames need images: each segment's final pose ends the motion of the frame before it.
        slots = [k for start, stop in candidates for k in range(start, stop - 1)]
        bar.reset(total=len(slots))
        with clock("decoding"):
            images = _decode(recording, timeline, slots, settings.image_size, bar)
        with clock("resampling"):
            timeline.drop_undecodable([k for k in slots if k not in images])
            segments = timeline.segments(min_poses)
        if segments:
            with clock("encoding"):
                _write(root, settings, timeline, segments, images, bar)
    except Exception as err:  # a damaged file may fail anywhere in a reader or a decoder
        shutil.rmtree(root, ignore_errors=True)
        if not isinstance(err, RecordingError):
            logger.warning("Unexpected error converting %s", recording.name, exc_info=True)
        reason = str(err) if isinstance(err, RecordingError) else one_line(err)
        return {**entry, "status": "failed", "reason": reason, "seconds": clock.seconds}
    finally:
        bar.close()
    status = "converted" if segments else "empty"
    return {
        **entry,
        "status": status,
        "reason": None if segments else f"no segment of at least {settings.min_segment_frames} frames",
        "robot": recording.robot,
        "episodes": len(segments),
        "frames": sum(stop - start - 1 for start, stop in segments),
        # end_s is the final pose's time: where the last frame's motion ends (that pose is no frame).
        "segments": [
            {"start_s": float(timeline.times[a]), "end_s": float(timeline.times[b - 1]), "frames": b - a - 1}
            for a, b in segments
        ],
        "cuts": timeline.cuts,
        "faults": timeline.faults,
        "seconds": clock.seconds,
    }
