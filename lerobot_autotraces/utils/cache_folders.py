"""Folders computed once and reused: where they live, and how one is published whole or not at all."""

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


def cache_root() -> Path:
    """`$AUTOTRACES_CACHE`, else `$HF_HOME/autotraces`, else `~/.cache/huggingface/autotraces`."""
    hf_home = Path(os.environ.get("HF_HOME", "~/.cache/huggingface"))
    return Path(os.environ.get("AUTOTRACES_CACHE") or hf_home / "autotraces").expanduser()


def publish_folder(target: Path, write: Callable[[Path], None]) -> Path:
    """`write(tmp)` into a temporary sibling, then rename: a killed run leaves no half cache behind."""
    target.parent.mkdir(parents=True, exist_ok=True)
    for stale in target.parent.glob(f".{target.name}.*"):  # left by killed runs; a live one takes minutes
        if time.time() - stale.stat().st_mtime > 3600:
            shutil.rmtree(stale, ignore_errors=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        write(tmp)
        try:
            tmp.rename(target)
        except OSError:
            if not target.is_dir():
                raise  # otherwise a concurrent run finished first: keep its copy
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target
