"""Raw streams -> frames at the dataset rate, and the continuous segments that become episodes.

Every sample time t0 + k/fps is paired with the nearest camera frame within the pairing tolerance
and with the odometry interpolated at that frame's time (yaw along the shorter arc). A step from
one frame to the next is cut where data is missing, where the odometry jumps faster than a robot
can move, and where the robot stops or reverses (GNM's rule: forward motion, the displacement
projected on the heading, below 1e-5 m). Faults (NaN, duplicate or out-of-order stamps, jumps,
undecodable images) are named in `Timeline.faults`; ordinary cuts are only counted. Odometry from before
the first image is kept at the same rate (`Timeline.lead`) as the history of the first frames: the robot
was already driving, and a history clamped to its first pose would say it stood still.
"""

from dataclasses import dataclass, field

import numpy as np

from lerobot_autotraces.dataset_contract import wrap_angle

from .recording import RecordingError, Streams

# Reasons a step between two frames is cut, as counted in the report.
CUT_REASONS = ("stop_or_reverse", "odometry_jump", "missing_data", "undecodable_image")
# Odometry stamps closer than this still need a jump this long over the speed cap (timestamp jitter).
JUMP_MIN_DT_S = 0.1
# Faults of one kind named in the report per recording; the rest are counted.
MAX_NAMED_FAULTS = 10
# Most poses kept from before the first image: the longest history a dataset holds.
MAX_LEAD_POSES = 64


@dataclass(frozen=True)
class SamplingSettings:
    # Output frame rate (Hz).
    fps: int
    # Largest time offset between a sample time and its image, and between an image and odometry (s).
    pair_tolerance_s: float
    # Odometry faster than this between two messages or two frames is a jump (m/s).
    max_speed_mps: float
    # GNM's stop/reverse rule: a step whose forward motion is below this ends the segment (m).
    min_forward_m: float = 1e-5


@dataclass
class Timeline:
    """A recording sampled at the dataset rate: slot k is the frame nearest t0 + k/fps."""

    image_index: np.ndarray  # (K,) int64 position in Streams.image_times; -1 where no image paired
    times: np.ndarray  # (K,) float64 the paired image's time (the sample time where none)
    poses: np.ndarray  # (K, 3) float64 odometry at `times`
    usable: np.ndarray  # (K,) bool
    linked: np.ndarray  # (K-1,) bool: the step k -> k+1 stays inside one segment
    cuts: dict[str, int]  # steps or frames cut, per CUT_REASONS
    faults: list[str]  # what was wrong with the input, one line each
    # (M, 3) odometry at times[0] - M/fps, ..., times[0] - 1/fps: the history of slot 0 (M may be 0).
    lead: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))

    def drop_undecodable(self, slots: list[int]) -> None:
        """Frames whose image did not decode leave the timeline; segments split there."""
        self.usable[slots] = False
        self.cuts["undecodable_image"] += len(slots)
        messages = [f"image {self.image_index[k]} at t={self.times[k]:.2f} s does not decode" for k in slots]
        _name(self.faults, messages, "undecodable images")

    def segments(self, min_poses: int) -> list[tuple[int, int]]:
        """Maximal runs [start, stop) of usable, linked slots with at least `min_poses` poses.

        A run of K poses becomes K-1 frames: its last pose only ends the motion of the frame before.
        """
        link = self.linked & self.usable[:-1] & self.usable[1:]
        starts = np.flatnonzero(self.usable & np.concatenate([[True], ~link]))
        stops = np.flatnonzero(self.usable & np.concatenate([~link, [True]])) + 1
        return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True) if b - a >= min_poses]


def _name(faults: list[str], messages: list[str], what: str) -> None:
    faults.extend(messages[:MAX_NAMED_FAULTS])
    if len(messages) > MAX_NAMED_FAULTS:
        faults.append(f"... and {len(messages) - MAX_NAMED_FAULTS} more {what}")


def _clean(times: np.ndarray, finite: np.ndarray, what: str, faults: list[str]) -> np.ndarray:
    """Positions of the finite samples in time order, first of each duplicated stamp kept."""
    if (~finite).any():
        faults.append(f"{what}: {(~finite).sum()} messages with NaN or infinite values dropped")
    keep = np.flatnonzero(finite)
    if (np.diff(times[keep]) < 0).any():
        faults.append(f"{what}: timestamps out of order (sorted)")
    keep = keep[np.argsort(times[keep], kind="stable")]
    duplicate = np.diff(times[keep], prepend=-np.inf) == 0  # as long as keep, even when it is empty
    if duplicate.any():
        faults.append(f"{what}: {duplicate.sum()} messages with a duplicate timestamp dropped")
    return keep[~duplicate]


def _require_finite_odometry(pose_times: np.ndarray, poses: np.ndarray) -> None:
    """A one-line RecordingError when no odometry message has a finite position (or yaw, or stamp)."""
    if len(poses) == 0:
        return  # "0 usable odometry messages" says it
    for what, finite in (
        ("position", np.isfinite(poses[:, :2]).all(1)),
        ("yaw", np.isfinite(poses[:, 2])),
        ("timestamp", np.isfinite(pose_times)),
    ):
        if not finite.any():
            raise RecordingError(f"no finite odometry {what} (all {len(poses)} messages are NaN or infinite)")


def _interpolate(
    odo_t: np.ndarray, odo_p: np.ndarray, query: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Poses at `query`, and whether each lies inside the odometry's time range (no extrapolation) with
    a message within `tolerance`."""
    i = np.clip(np.searchsorted(odo_t, query, side="right"), 1, len(odo_t) - 1)
    t_left, t_right = odo_t[i - 1], odo_t[i]
    w = np.clip((query - t_left) / (t_right - t_left), 0.0, 1.0)
    left, right = odo_p[i - 1], odo_p[i]
    poses = np.empty((len(query), 3))
    poses[:, :2] = left[:, :2] + w[:, None] * (right[:, :2] - left[:, :2])
    poses[:, 2] = wrap_angle(left[:, 2] + w * wrap_angle(right[:, 2] - left[:, 2]))
    near = np.minimum(np.abs(query - t_left), np.abs(t_right - query)) <= tolerance
    near &= (query >= odo_t[0]) & (query <= odo_t[-1])
    return poses, near


def _pair(img_t: np.ndarray, grid: np.ndarray, tolerance: float) -> tuple[np.ndarray, np.ndarray]:
    """The image nearest each sample time, and whether it is within `tolerance` and not the image of
    a closer sample time (an image rate below fps leaves gaps rather than repeated frames)."""
    right = np.minimum(np.searchsorted(img_t, grid), len(img_t) - 1)
    left = np.maximum(right - 1, 0)
    nearest = np.where(np.abs(img_t[left] - grid) <= np.abs(img_t[right] - grid), left, right)
    offset = np.abs(img_t[nearest] - grid)
    candidates = np.flatnonzero(offset <= tolerance)
    candidates = candidates[np.lexsort((offset[candidates], nearest[candidates]))]
    first_use = np.concatenate([[True], np.diff(nearest[candidates]) != 0])
    paired = np.zeros(len(grid), dtype=bool)
    paired[candidates[first_use]] = True
    return nearest, paired


def _lead(
    odo_t: np.ndarray, odo_p: np.ndarray, start: float, first: np.ndarray, settings: SamplingSettings
) -> np.ndarray:
    """Odometry at start - M/fps, ..., start - 1/fps for the longest run M (up to MAX_LEAD_POSES) that
    lies within the odometry's range and moves no faster than the speed cap on the way to `first`."""
    times = start - np.arange(MAX_LEAD_POSES, 0, -1) / settings.fps
    poses, near = _interpolate(odo_t, odo_p, times, settings.pair_tolerance_s)
    joined = np.concatenate([poses, first[None]])
    dt = 1.0 / settings.fps
    fast = np.linalg.norm(np.diff(joined[:, :2], axis=0), axis=1) > settings.max_speed_mps * max(
        dt, JUMP_MIN_DT_S
    )
    broken = np.flatnonzero(~near | fast)  # a pose out of range, or the step after it a jump
    return poses[broken[-1] + 1 :] if len(broken) else poses


def sample(streams: Streams, settings: SamplingSettings) -> Timeline:
    """Pair, resample and mark the cuts of one recording; RecordingError when nothing is usable."""
    faults = list(streams.dropped)
    pose_times = np.asarray(streams.pose_times, dtype=np.float64)
    pose_values = np.asarray(streams.poses, dtype=np.float64).reshape(-1, 3)
    image_times = np.asarray(streams.image_times, dtype=np.float64)
    _require_finite_odometry(pose_times, pose_values)
    keep = _clean(pose_times, np.isfinite(pose_values).all(1) & np.isfinite(pose_times), "odometry", faults)
    odo_t, odo_p = pose_times[keep], pose_values[keep]
    image_order = _clean(image_times, np.isfinite(image_times), "images", faults)
    img_t = image_times[image_order]
    if len(odo_t) < 2:
        raise RecordingError(f"{len(odo_t)} usable odometry messages (need 2)")
    if len(img_t) == 0:
        raise RecordingError("no usable images")
    first = np.searchsorted(img_t, odo_t[0])  # the grid starts on the first image with odometry around it
    if first == len(img_t) or img_t[first] > odo_t[-1]:
        raise RecordingError("the image and odometry time ranges do not overlap")
    start, end = img_t[first], min(img_t[-1], odo_t[-1])

    tol = settings.pair_tolerance_s
    grid = start + np.arange(int(np.floor((end - start) * settings.fps + 1e-9)) + 1) / settings.fps
    nearest, paired = _pair(img_t, grid, tol)
    times = np.where(paired, img_t[nearest], grid)
    poses, near = _interpolate(odo_t, odo_p, times, tol)
    usable = paired & near
    cuts = dict.fromkeys(CUT_REASONS, 0)
    cuts["missing_data"] = int((~usable).sum())

    # Odometry jumps between raw messages: frames interpolated across one are unusable, steps over one cut.
    step = np.linalg.norm(np.diff(odo_p[:, :2], axis=0), axis=1)
    dt = np.diff(odo_t)
    jumps = np.flatnonzero(step > settings.max_speed_mps * np.maximum(dt, JUMP_MIN_DT_S))
    messages = [f"odometry jumps {step[j]:.2f} m in {dt[j]:.3f} s at t={odo_t[j]:.2f} s" for j in jumps]
    _name(faults, messages, "odometry jumps")
    jump_start, jump_end = odo_t[jumps], odo_t[jumps + 1]
    inside = np.searchsorted(jump_start, times, side="left") - np.searchsorted(jump_end, times, side="right")
    in_jump = usable & (inside > 0)
    usable &= ~in_jump
    over_jump = np.searchsorted(jump_end, times[1:], side="right") - np.searchsorted(jump_start, times[:-1])
    linked = over_jump <= 0

    # Between frames: the speed cap again (coarse odometry) and GNM's forward-motion rule.
    delta = poses[1:, :2] - poses[:-1, :2]
    distance = np.linalg.norm(delta, axis=1)
    fast = distance > settings.max_speed_mps * np.maximum(np.diff(times), JUMP_MIN_DT_S)
    forward = delta[:, 0] * np.cos(poses[:-1, 2]) + delta[:, 1] * np.sin(poses[:-1, 2])
    both = usable[:-1] & usable[1:]
    jump_cut = both & (~linked | fast)
    stop_cut = both & ~jump_cut & (forward < settings.min_forward_m)
    messages = [
        f"pose jumps {distance[k]:.2f} m between frames at t={times[k]:.2f} s"
        for k in np.flatnonzero(both & linked & fast)
    ]
    _name(faults, messages, "jumps between frames")
    cuts["odometry_jump"] = int(jump_cut.sum() + in_jump.sum())
    cuts["stop_or_reverse"] = int(stop_cut.sum())
    return Timeline(
        lead=_lead(odo_t, odo_p, times[0], poses[0], settings),
        image_index=np.where(paired, image_order[nearest], -1),
        times=times,
        poses=poses,
        usable=usable,
        linked=~(jump_cut | stop_cut),
        cuts=cuts,
        faults=faults,
    )
