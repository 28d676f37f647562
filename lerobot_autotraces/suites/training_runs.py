"""Stock lerobot-train runs of a suite: started, resumed when interrupted, done only at their last step."""

import json
import logging
import os
import re
import subprocess
import sys
from pathlib import Path

from lerobot.configs.train import TRAIN_CONFIG_NAME
from lerobot.utils.constants import TRAINING_STEP
from tqdm import tqdm

from .owned_paths import UnsafeRemoval, check_owned, remove_owned

logger = logging.getLogger(__name__)

CHECKPOINT_REF = re.compile(r"\{checkpoint:([^}]+)\}")


def resolve_checkpoint_refs(args: list[str], checkpoints: dict[str, Path | None]) -> list[str]:
    """Replace `{checkpoint:NAME}` with the last checkpoint of the suite's earlier method NAME."""

    def replace(match: re.Match) -> str:
        name = match.group(1)
        if checkpoints.get(name) is None:
            raise ValueError(
                f"{match.group(0)} names no earlier trained method of the suite (trained so far: "
                f"{sorted(k for k, v in checkpoints.items() if v is not None)})."
            )
        return str(checkpoints[name])

    return [CHECKPOINT_REF.sub(replace, arg) for arg in args]


def saved_checkpoints(run_dir: Path) -> list[tuple[int, Path]]:
    """(step, pretrained_model) of every complete checkpoint a run saved, by step."""
    found = []
    for folder in (run_dir / "checkpoints").glob("[0-9]*"):
        model = folder / "pretrained_model"
        if (
            folder.name.isdigit()
            and (model / "model.safetensors").is_file()
            and (model / "config.json").is_file()
        ):
            found.append((int(folder.name), model))
    return sorted(found)


def samples_seen(step: int, checkpoint: Path) -> int | None:
    """Training samples a checkpoint has seen: its step times the batch size of its train_config.json
    (None when that is not readable)."""
    try:
        batch_size = json.loads((checkpoint / TRAIN_CONFIG_NAME).read_text())["batch_size"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return step * int(batch_size) if isinstance(batch_size, int) else None


def last_checkpoint(run_dir: Path) -> Path:
    return run_dir / "checkpoints" / "last" / "pretrained_model"


def _saved_step(run_dir: Path) -> int | None:
    """The step of the run's last complete checkpoint (LeRobot's training_state), None when there is none."""
    state = run_dir / "checkpoints" / "last" / "training_state" / TRAINING_STEP
    if not (state.is_file() and (last_checkpoint(run_dir) / "model.safetensors").is_file()):
        return None
    try:
        return int(json.loads(state.read_text())["step"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _steps_argument(train_args: list[str]) -> int | None:
    """`--steps=N` of the suite's arguments, if it gives one."""
    return next((int(arg.split("=", 1)[1]) for arg in train_args if arg.startswith("--steps=")), None)


def _configured_steps(train_args: list[str], run_dir: Path) -> int:
    """`--steps=N` of the suite, else the steps the run's own train_config.json was started with."""
    if (steps := _steps_argument(train_args)) is not None:
        return steps
    train_config = last_checkpoint(run_dir) / TRAIN_CONFIG_NAME
    return int(json.loads(train_config.read_text())["steps"])


# lerobot-train's log lines carry `step:<n>` (1K = 1000, as LeRobot's MetricsTracker prints it).
_LOGGED_STEP = re.compile(r"\bstep:(\d+(?:\.\d+)?)([KMB]?)\b")
_SUFFIXES = {"": 1, "K": 1e3, "M": 1e6, "B": 1e9}


def logged_step(line: str) -> int | None:
    """The training step a lerobot-train log line reports, if it reports one."""
    match = _LOGGED_STEP.search(line)
    return None if match is None else int(float(match.group(1)) * _SUFFIXES[match.group(2)])


def _run_lerobot_train(name: str, args: list[str], log: Path, steps: int | None, start: int = 0) -> None:
    """Stock lerobot-train with its whole output in `log` and, on the console, a progress bar of its steps."""
    command = [str(Path(sys.executable).parent / "lerobot-train"), *args]
    logger.info(
        "%s: training%s with lerobot-train; its log: %s", name, f" to step {steps}" if steps else "", log
    )
    logger.debug("%s: %s", name, " ".join(command))
    log.parent.mkdir(parents=True, exist_ok=True)
    with (
        open(log, "a", buffering=1) as out,  # line by line: a `tail -f` of the log follows the run
        tqdm(total=steps, initial=start, desc=name, unit="step", dynamic_ncols=True) as bar,
        subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=dict(os.environ)
        ) as process,
    ):
        for line in process.stdout:
            out.write(line)
            step = logged_step(line)
            if step is not None and step > bar.n:
                bar.update(step - bar.n)
        returncode = process.wait()
    if returncode != 0:
        raise RuntimeError(f"Training {name} failed (exit {returncode}); see {log}.")


def _check_same_arguments(name: str, args: list[str], run_dir: Path) -> None:
    """A run is reused only for the arguments it was started with: a changed recipe must not pass as done."""
    record = run_dir.parent / f"{run_dir.name}.args.json"
    if not record.is_file():
        record.parent.mkdir(parents=True, exist_ok=True)
        record.write_text(json.dumps(args, indent=1))
        return
    started_with = json.loads(record.read_text())
    if started_with != args:
        raise RuntimeError(
            f"{name}: {run_dir} was trained with other arguments ({record}); delete the run (and its "
            "evaluations) or give the method another name."
        )


def initial_policy_dir(run_dir: Path) -> Path:
    """Where a method that starts from world-pretrained perception keeps its initial policy."""
    return run_dir.parent / f"{run_dir.name}.init"


def run_files(run_dir: Path) -> list[Path]:
    """A run's folder, log, recorded arguments and initial policy: what a rerun of the suite may remove."""
    parent, name = run_dir.parent, run_dir.name
    return [run_dir, parent / f"{name}.log", parent / f"{name}.args.json", initial_policy_dir(run_dir)]


def train_method(
    name: str,
    train_args: list[str],
    dataset_repo_id: str,
    dataset_root: str,
    run_dir: Path,
    runs_root: Path | None = None,
) -> Path:
    """Run stock lerobot-train for one method until its last checkpoint is at the configured step.

    A finished run with the same arguments is reused; an interrupted one resumes from its last complete
    checkpoint (LeRobot's `--resume`), or starts afresh when it saved none. Nothing outside `runs_root`
    (the suite's `runs/`, default the run's parent folder) is ever removed, nor a symbolic link.
    """
    root = run_dir.parent if runs_root is None else runs_root
    for path in run_files(run_dir):
        check_owned(path, root)  # before anything is read or written there
    log = run_dir.parent / f"{run_dir.name}.log"
    step = _saved_step(run_dir)
    if step is None:
        remove_owned(run_dir.parent / f"{run_dir.name}.args.json", root)
    _check_same_arguments(name, [*train_args, dataset_repo_id, str(dataset_root)], run_dir)
    if step is not None:
        target = _configured_steps(train_args, run_dir)
        if step >= target:
            logger.info("%s: using the finished run in %s (step %d)", name, run_dir, step)
            return last_checkpoint(run_dir)
        logger.info("%s: resuming the run in %s at step %d of %d", name, run_dir, step, target)
        train_config = last_checkpoint(run_dir) / TRAIN_CONFIG_NAME
        resume = [f"--config_path={train_config}", "--resume=true", f"--steps={target}"]
        _run_lerobot_train(name, resume, log, target, start=step)
    else:
        if run_dir.exists():
            # Killed before its first checkpoint: lerobot-train refuses an existing output dir.
            if saved := sorted(run_dir.glob("checkpoints/*/pretrained_model/model.safetensors")):
                raise UnsafeRemoval(
                    f"{name}: {run_dir} holds a saved model ({saved[-1].parent}) but no complete training "
                    "state to resume from; the suite never deletes saved checkpoints: move that folder away "
                    "or give the method another name"
                )
            logger.info("%s: removing the run in %s, which saved no checkpoint", name, run_dir)
            remove_owned(run_dir, root)
        remove_owned(log, root)
        args = [
            *train_args,
            f"--dataset.repo_id={dataset_repo_id}",
            f"--dataset.root={dataset_root}",
            f"--output_dir={run_dir}",
        ]
        _run_lerobot_train(name, args, log, _steps_argument(train_args))
        target = _configured_steps(train_args, run_dir) if _saved_step(run_dir) is not None else None
    step = _saved_step(run_dir)
    if step is None or target is None or step < target:
        raise RuntimeError(
            f"Training {name} exited but its last checkpoint is at step {step}, not {target}; see {log}."
        )
    return last_checkpoint(run_dir)
