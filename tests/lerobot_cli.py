"""Stock LeRobot command lines as a user runs them: the installed entry points, offline, on the CPU."""

import os
import subprocess
import sys
from pathlib import Path

BIN = Path(sys.executable).parent
# What every test run of lerobot-train passes (a later flag of the same name wins).
TRAIN_ARGS = ("--policy.device=cpu", "--policy.push_to_hub=false", "--num_workers=0", "--batch_size=2")


def run_cli(
    tool: str, *args: str, timeout: int = 600, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """An installed LeRobot (or AutoTraces) command, offline, its output captured; `env` adds variables."""
    env = dict(os.environ, HF_HUB_OFFLINE="1", **(env or {}))
    return subprocess.run([str(BIN / tool), *args], capture_output=True, text=True, env=env, timeout=timeout)


def lerobot_train(
    *args: str, check: bool = True, env: dict[str, str] | None = None
) -> subprocess.CompletedProcess:
    """Stock lerobot-train with TRAIN_ARGS; with `check`, a failure fails the test with the log's tail."""
    result = run_cli("lerobot-train", *TRAIN_ARGS, *args, env=env)
    if check:
        assert result.returncode == 0, (result.stdout + result.stderr)[-4000:]
    return result


def train_checkpoint(output_dir: Path, *args: str) -> Path:
    """Two steps of lerobot-train into `output_dir`; the last checkpoint's pretrained_model folder."""
    lerobot_train(*args, "--steps=2", "--save_freq=2", f"--output_dir={output_dir}")
    return output_dir / "checkpoints" / "last" / "pretrained_model"
