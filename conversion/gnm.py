"""GNM processed-format reader (GoStanford and any GNM dataset): `0.jpg ... (N-1).jpg` + `traj_data.pkl`."""

import math
import pickle
from collections.abc import Set
from dataclasses import InitVar, dataclass, field
from pathlib import Path

import numpy as np

from .raw_io import decode_rgb, one_line
from .recording import Recording, RecordingError, Streams

TRAJ_FILE = "traj_data.pkl"
SOURCES = ("gnm", "gostanford")
# The globals numpy arrays (any protocol, numpy 1.x or 2.x spelling) and plain containers need.
_ALLOWED_GLOBALS = frozenset(
    {(f"numpy.{core}.multiarray", name) for core in ("core", "_core") for name in ("_reconstruct", "scalar")}
    | {(f"numpy.{core}.numeric", "_frombuffer") for core in ("core", "_core")}
    | {("numpy", "ndarray"), ("numpy", "dtype"), ("_codecs", "encode")}
    | {("builtins", "set"), ("builtins", "frozenset")}
)


class _Refused(pickle.UnpicklingError):
    """A pickle asked for a global outside the allow-list."""


class _NumpyOnlyUnpickler(pickle.Unpickler):
    """Unpickling runs whatever callables a pickle names, and trajectories come from the internet."""

    def find_class(self, module: str, name: str) -> object:
        if (module, name) not in _ALLOWED_GLOBALS:
            raise _Refused(f"{module}.{name}")
        return super().find_class(module, name)


def load_traj_data(path: Path) -> object:
    """The unpickled contents of a traj_data.pkl; RecordingError for refused globals or unreadable bytes."""
    try:
        with open(path, "rb") as f:
            return _NumpyOnlyUnpickler(f).load()
    except _Refused as err:
        raise RecordingError(f"{path}: refusing to unpickle {err}") from err
    except Exception as err:  # unpickling damaged bytes can raise almost any exception
        raise RecordingError(f"{path}: unreadable pickle ({one_line(err)})") from err


def gnm_split_group(name: str, all_names: Set[str]) -> str:
    """The twin's name for a GoStanford `F` copy with a twin (`no10vcF_10_0` -> `no10vc_10_0`), else name."""
    head, sep, rest = name.partition("_")
    if len(head) > 1 and head.endswith("F"):
        twin = head[:-1] + sep + rest
        if twin in all_names:
            return twin
    return name


def discover_gnm_trajectories(raw_dir: Path | str) -> list[Path]:
    """Every folder under raw_dir (itself included) that holds a traj_data.pkl, sorted."""
    return sorted(pkl.parent for pkl in Path(raw_dir).rglob(TRAJ_FILE) if pkl.is_file())


@dataclass
class GnmTrajectory(Recording):
    """One trajectory folder. Frames are evenly spaced at `native_fps` (the format stores no timestamps).

    `all_names` are the names of every trajectory of the run, for the GoStanford twin rule.
    """

    path: Path
    native_fps: float
    source: str = "gnm"
    robot: str = "unknown"
    all_names: InitVar[Set[str]] = frozenset()
    name: str = field(init=False)
    split_group: str = field(init=False)

    def __post_init__(self, all_names: Set[str]) -> None:
        if self.source not in SOURCES:
            raise ValueError(f"source must be one of {SOURCES}, not {self.source!r}")
        if not (math.isfinite(self.native_fps) and self.native_fps > 0):
            raise ValueError(f"native_fps must be positive, not {self.native_fps}")
        self.path = Path(self.path)
        self.name = self.path.name
        self.split_group = gnm_split_group(self.name, all_names)

    def read_streams(self) -> Streams:
        position, yaw = self._trajectory()
        missing = [i for i in range(len(position)) if not self._image_path(i).is_file()]
        if missing:
            raise RecordingError(
                f"{self.path}: {len(missing)} of {len(position)} images missing (first: {missing[0]}.jpg)"
            )
        times = np.arange(len(position), dtype=np.float64) / self.native_fps
        return Streams(image_times=times, pose_times=times.copy(), poses=np.column_stack([position, yaw]))

    def load_images(self, indices: list[int]) -> list[np.ndarray | None]:
        """Decodes the wanted files; an unreadable or undecodable one gives None."""
        count = len(self._trajectory()[0])
        if any(not 0 <= i < count for i in indices):
            raise IndexError(f"{self.path}: image index out of range 0..{count - 1}")
        decoded: dict[int, np.ndarray | None] = {}
        for i in set(indices):
            try:
                decoded[i] = decode_rgb(self._image_path(i).read_bytes())
            except OSError:
                decoded[i] = None
        return [decoded[i] for i in indices]

    def _image_path(self, index: int) -> Path:
        return self.path / f"{index}.jpg"

    def _trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N, 2) and yaw (N,) as float64, from object arrays and (N, 1) yaw too."""
        pkl = self.path / TRAJ_FILE
        data = load_traj_data(pkl)
        if not isinstance(data, dict) or not {"position", "yaw"} <= data.keys():
            raise RecordingError(f"{pkl}: expected a dict with 'position' and 'yaw'")
        try:
            position = np.asarray(data["position"], dtype=np.float64)
            yaw = np.asarray(data["yaw"], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise RecordingError(f"{pkl}: position / yaw are not numbers ({one_line(err)})") from err
        if yaw.ndim == 2 and yaw.shape[1] == 1:
            yaw = yaw[:, 0]
        if position.ndim != 2 or position.shape[1] != 2 or yaw.shape != (len(position),):
            raise RecordingError(f"{pkl}: position {position.shape} and yaw {yaw.shape} are not (N, 2), (N,)")
        if len(position) == 0:
            raise RecordingError(f"{pkl}: the trajectory is empty")
        return position, yaw
