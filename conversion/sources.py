"""Which recordings a raw folder holds, per source, as lazily opened readers (nothing is read here)."""

from pathlib import Path

from .errors import ConversionError
from .gnm import GnmTrajectory, discover_gnm_trajectories
from .recon import ReconFile
from .recording import Recording
from .scand import ScandBag

SOURCES = ("scand", "gostanford", "recon", "gnm")
# GNM's processing samples every dataset at 4 Hz; RECON's recording rate is not confirmed (3 Hz in the
# Open X-Embodiment port's metadata), so both formats, which store no clock, default to 4 Hz.
DEFAULT_NATIVE_FPS = 4.0
_SUFFIXES = {"scand": (".bag",), "recon": (".hdf5", ".h5")}


def _files(raw: Path, suffixes: tuple[str, ...]) -> list[Path]:
    if raw.is_file():
        return [raw]
    return sorted(p for p in raw.rglob("*") if p.suffix.lower() in suffixes and p.is_file())


def discover(source: str, raw_dir: Path, native_fps: float) -> list[Recording]:
    """The source's recordings under raw_dir (recursively, sorted by path), or raw_dir itself."""
    raw = Path(raw_dir)
    if not raw.exists():
        raise ConversionError(f"--raw_dir={raw} does not exist")
    if source == "scand":
        return [ScandBag(path) for path in _files(raw, _SUFFIXES["scand"])]
    if source == "recon":
        return [ReconFile(path, native_fps) for path in _files(raw, _SUFFIXES["recon"])]
    if source in ("gostanford", "gnm"):
        folders = discover_gnm_trajectories(raw)
        names = frozenset(folder.name for folder in folders)
        return [GnmTrajectory(folder, native_fps, source=source, all_names=names) for folder in folders]
    raise ConversionError(f"--source must be one of {', '.join(SOURCES)}, not {source!r}")
