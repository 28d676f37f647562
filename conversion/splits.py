"""Train/val/test by split group (a bag, an HDF5 file, a GNM trajectory with its twin), never by segment."""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import ConversionError
from .recording import Recording

SPLITS = ("train", "val", "test")
# The splits a GNM split folder lists (it has no validation split: val is drawn from its train names).
FILE_SPLITS = ("train", "test")
SPLIT_NAMES_FILE = "traj_names.txt"


@dataclass(frozen=True)
class SplitFile:
    """Names listed for the test split and, for a GNM split folder, for the train split."""

    test: frozenset[str]
    # None: everything not listed in `test` is train (a single traj_names.txt).
    train: frozenset[str] | None


def _names(path: Path) -> frozenset[str]:
    try:
        lines = path.read_text().splitlines()
    except OSError as err:
        raise ConversionError(f"cannot read split file {path}: {err.strerror or err}") from err
    return frozenset(line.strip() for line in lines if line.strip() and not line.startswith("#"))


def read_split_file(path: Path) -> SplitFile:
    """A GNM traj_names.txt (the test names), or a GNM split folder holding train/ and test/traj_names.txt."""
    path = Path(path)
    if path.is_dir():
        files = {split: path / split / SPLIT_NAMES_FILE for split in FILE_SPLITS}
        if not all(file.is_file() for file in files.values()):
            raise ConversionError(f"--split_file={path}: a folder needs train/ and test/{SPLIT_NAMES_FILE}")
        return SplitFile(test=_names(files["test"]), train=_names(files["train"]))
    if not path.is_file():
        raise ConversionError(f"--split_file={path} does not exist")
    return SplitFile(test=_names(path), train=None)


def _with_file_stems(names: frozenset[str]) -> frozenset[str]:
    """The names plus `<file>` for every GNM per-segment name `<file>_<k>`."""
    stems = {head for head, _, tail in (name.rpartition("_") for name in names) if tail.isdigit() and head}
    return names | stems


def split_counts(groups: int, test_fraction: float, val_fraction: float) -> tuple[int, int]:
    """How many of `groups` go to test and to val: round(fraction * groups) each, at least one of each
    split whose fraction is positive while train keeps one group (test is served before val)."""
    n_test, n_val = round(test_fraction * groups), round(val_fraction * groups)
    n_test = max(n_test, 1) if test_fraction > 0 else n_test
    n_val = max(n_val, 1) if val_fraction > 0 else n_val
    n_test = min(n_test, max(groups - 1, 0))
    n_val = min(n_val, max(groups - 1 - n_test, 0))
    return n_test, n_val


def _draw(groups: list[str], test_fraction: float, val_fraction: float, seed: int) -> dict[str, str]:
    """A seeded permutation of the sorted groups: test first, then val, the rest train. The test draw
    does not depend on val_fraction, so adding a validation split leaves the test split as it was."""
    n_test, n_val = split_counts(len(groups), test_fraction, val_fraction)
    order = [groups[i] for i in np.random.default_rng(seed).permutation(len(groups))]
    split = dict.fromkeys(order[:n_test], "test") | dict.fromkeys(order[n_test : n_test + n_val], "val")
    return {group: split.get(group, "train") for group in groups}


def assign_splits(
    recordings: list[Recording],
    test_fraction: float,
    seed: int,
    split_file: SplitFile | None = None,
    segment_names: bool = False,
    val_fraction: float = 0.0,
) -> list[str | None]:
    """The split of each recording; None for a recording a split folder lists in neither split.

    Without a split file, a seeded permutation of the sorted groups puts round(test_fraction * groups)
    of them in test and round(val_fraction * groups) in val (see `split_counts`: train is never emptied).
    With one, a group is test when any of its recordings is listed in test, and val is drawn the same
    way from the groups the file puts in train. `segment_names` matches GNM's names of processed
    segments (`<bag or HDF5 stem>_<k>`) against whole files, for SCAND and RECON.
    """
    members: dict[str, set[str]] = {}
    for recording in recordings:
        members.setdefault(recording.split_group, set()).add(recording.name)
    groups = sorted(members)
    if split_file is not None:
        expand = _with_file_stems if segment_names else (lambda names: names)
        test_names = expand(split_file.test)
        train_names = None if split_file.train is None else expand(split_file.train)
        group_split: dict[str, str | None] = {}
        for group in groups:
            names = members[group] | {group}
            if names & test_names:
                group_split[group] = "test"
            elif train_names is None or names & train_names:
                group_split[group] = "train"
            else:
                group_split[group] = None
        train = [group for group in groups if group_split[group] == "train"]
        group_split |= _draw(train, 0.0, val_fraction, seed)
    else:
        group_split = dict(_draw(groups, test_fraction, val_fraction, seed))
    return [group_split[recording.split_group] for recording in recordings]
