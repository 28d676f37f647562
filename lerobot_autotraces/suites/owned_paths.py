"""The names a suite joins into paths, and the one way the suite's code removes what it wrote.

A suite's method, test-set and suite names become folder names under its output_dir (`runs/<method>`,
`eval/<test>/<method>`, ...), and a rerun removes some of those folders (a run that saved no checkpoint,
an incomplete evaluation). So a name must be one plain path component (`check_name`), and every removal
goes through `remove_owned`, which removes only what lies strictly inside the folder the command writes
and never a symbolic link: a name, a link or a `..` can never point a removal at anything else.
"""

import os
import re
import shutil
from collections import Counter
from collections.abc import Iterable
from pathlib import Path

from ..eval.metrics import EvalError

# Letters, digits, `-`, `_` and `.`, not starting with a dot: one path component, never `.` or `..`.
NAME = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
MAX_NAME_LENGTH = 128
NAME_RULE = "letters, digits, '-', '_' and '.', not starting with a dot"


class UnsafeRemoval(EvalError):
    """A removal that could reach beyond the folder the command owns: refused, nothing removed (a
    ValueError: bad input to `autotraces-benchmark` and `autotraces-eval` alike)."""


def check_name(kind: str, name: object) -> str:
    """`name` if it is a name (one folder name under output_dir), else a ValueError naming it."""
    if not isinstance(name, str) or len(name) > MAX_NAME_LENGTH or NAME.fullmatch(name) is None:
        raise ValueError(
            f"{kind} name {name!r} is not a name: use {NAME_RULE} (at most {MAX_NAME_LENGTH} characters); "
            "it becomes a folder name under output_dir"
        )
    return name


def check_unique_names(kind: str, names: Iterable[object]) -> None:
    """Every one of `names` a name (`check_name`) and none given twice."""
    names = [check_name(kind, name) for name in names]
    repeated = sorted(name for name, count in Counter(names).items() if count > 1)
    if repeated:
        raise ValueError(f"{kind} names must be unique within a suite; given more than once: {repeated}")


def check_owned(path: Path | str, root: Path | str) -> Path:
    """The resolved `path` if removing it removes only what the command owns, else UnsafeRemoval.

    Owned: not a symbolic link itself, and strictly inside `root` once both are resolved (symbolic links
    in between followed), so `root` itself, `..`, an absolute path or a link out of `root` never are.
    """
    path = Path(path)
    if path.is_symlink():
        raise UnsafeRemoval(
            f"refusing to remove {path}: it is a symbolic link (to {os.readlink(path)}); only folders this "
            "command created are removed"
        )
    owner, target = Path(root).resolve(), path.resolve()
    if owner not in target.parents:
        raise UnsafeRemoval(
            f"refusing to remove {path}: it resolves to {target}, which is not inside {owner}, the folder "
            "this command writes"
        )
    return target


def remove_owned(path: Path | str, root: Path | str) -> bool:
    """Remove the folder or file `path` if `check_owned` allows it (else UnsafeRemoval, nothing removed).

    Links inside a removed folder are removed as links: their targets stay. Returns whether anything was
    there to remove.
    """
    target = check_owned(path, root)
    if not target.exists():
        return False
    if target.is_dir():
        shutil.rmtree(target)
    else:
        target.unlink()
    return True
