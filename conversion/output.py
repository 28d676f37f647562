"""Atomic output: build in `OUT.partial-<pid>` next to OUT, move the splits and then the report into place.

The report is written last, so OUT holds a complete conversion exactly when OUT/conversion_report.json
exists. A killed run leaves only its partial folder (removed by the next run once its process is
gone) or, if killed while moving, splits without a report (replaced by a run with --overwrite=true).
Nothing this tool did not write is removed: a split folder must hold the dataset contract's metadata, a
partial folder its marker.
"""

import glob
import logging
import os
import shutil
from pathlib import Path

from lerobot_autotraces.dataset_contract import NAVIGATION_METADATA

from .errors import ConversionError
from .splits import SPLITS

logger = logging.getLogger(__name__)

REPORT_FILE = "conversion_report.json"
_PARTIAL = ".partial-"
# Inside a partial folder: only a folder holding it is ever removed as a dead run's.
_PARTIAL_MARKER = "autotraces-partial.txt"


def _running(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def begin(out: Path, overwrite: bool) -> Path:
    """Check OUT, remove stale partial folders of dead runs, and create this run's partial folder."""
    check_target(out, overwrite)
    return claim_partial(out)


def claim_partial(out: Path) -> Path:
    """This run's `OUT.partial-<pid>`, created after removing those of dead runs; another live run's is
    refused by its pid."""
    for stale in out.parent.glob(f"{glob.escape(out.name)}{_PARTIAL}*"):
        pid = stale.name.removeprefix(f"{out.name}{_PARTIAL}")
        if not (pid.isdigit() and (stale / _PARTIAL_MARKER).is_file()):
            continue  # a folder of a similar name that no run of this tool made
        if int(pid) != os.getpid() and _running(int(pid)):
            raise ConversionError(
                f"another conversion (pid {pid}) is writing {stale}; wait for it or stop it"
            )
        logger.info("Removing %s, left by an interrupted run", stale)
        shutil.rmtree(stale)
    partial = out.parent / f"{out.name}{_PARTIAL}{os.getpid()}"
    partial.mkdir(parents=True)
    (partial / _PARTIAL_MARKER).write_text("Being written by autotraces; removed when the run ends.\n")
    return partial


def check_target(out: Path, overwrite: bool) -> None:
    """Refuse an OUT that is a file, holds split folders that are not conversion output, or holds a
    conversion or splits without --overwrite."""
    if out.exists() and not out.is_dir():
        raise ConversionError(f"--output_dir={out} is a file, not a folder")
    if (out / REPORT_FILE).exists() and not overwrite:
        raise ConversionError(f"{out} already holds a conversion; pass --overwrite=true to replace it")
    present = [split for split in SPLITS if (out / split).exists()]
    for split in present:  # --overwrite replaces conversions only: another folder of a split's name stays
        if not (out / split / NAVIGATION_METADATA).is_file():
            raise ConversionError(
                f"{out / split} exists and is not a conversion output (no {NAVIGATION_METADATA}); it is "
                "never replaced, even with --overwrite=true: choose another --output_dir"
            )
    if present and not overwrite:  # e.g. a dataset autotraces-combine wrote, or an unfinished conversion
        raise ConversionError(
            f"{out} already holds {', '.join(present)}; pass --overwrite=true to replace "
            f"{'it' if len(present) == 1 else 'them'}"
        )


def publish(partial: Path, out: Path) -> None:
    """Move the splits built in `partial`, then its report, into OUT (old splits and report replaced)."""
    out.mkdir(parents=True, exist_ok=True)
    (out / REPORT_FILE).unlink(missing_ok=True)
    for split in SPLITS:
        if (out / split).exists():
            shutil.rmtree(out / split)
        if (partial / split).exists():
            os.replace(partial / split, out / split)
    os.replace(partial / REPORT_FILE, out / REPORT_FILE)
    shutil.rmtree(partial)
