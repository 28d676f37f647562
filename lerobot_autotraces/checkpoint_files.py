"""Reading a checkpoint's files as untrusted input: nothing in them may run code or fail without a name."""

from __future__ import annotations

import json
from pathlib import Path

from huggingface_hub import hf_hub_download
from huggingface_hub.errors import HfHubHTTPError
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor

CONFIG_FILE = "config.json"


def checkpoint_file(
    pretrained_name_or_path: str | Path,
    filename: str,
    revision: str | None = None,
    local_files_only: bool = False,
) -> Path:
    """One file of a checkpoint that is a local directory or a Hub repository."""
    path = Path(pretrained_name_or_path)
    if path.is_dir():
        return path / filename
    try:
        return Path(
            hf_hub_download(
                str(pretrained_name_or_path),
                filename,
                revision=revision,
                local_files_only=local_files_only,
            )
        )
    except (HfHubHTTPError, OSError, ValueError) as err:
        raise FileNotFoundError(
            f"autotraces: no {filename} in checkpoint {str(pretrained_name_or_path)!r} (not a local "
            f"directory, and the Hub gave: {type(err).__name__}: {err})"
        ) from err


def read_checkpoint_config(
    pretrained_name_or_path: str | Path, revision: str | None = None, local_files_only: bool = False
) -> tuple[Path, dict]:
    """The checkpoint's config.json as plain JSON (never as code), and where it was read."""
    file = checkpoint_file(pretrained_name_or_path, CONFIG_FILE, revision, local_files_only)
    try:
        config = json.loads(file.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"autotraces: cannot read checkpoint config {file}: {err}") from err
    if not isinstance(config, dict):
        raise ValueError(f"autotraces: checkpoint config {file} is not a JSON object")
    return file, config


def refuse_checkpoint_remote_code(
    pretrained_name_or_path: str | Path, revision: str | None = None, local_files_only: bool = False
) -> None:
    """A checkpoint is written by someone else: its wish to run a backbone's own code is never honoured.

    Custom code runs only when the user loading it says so on the command line
    (`--policy.trust_remote_code=true`, `autotraces-eval --trust_remote_code=true`), and AutoTraces never
    writes the flag into a checkpoint, so a file that sets it was made or edited by hand.
    """
    file, config = read_checkpoint_config(pretrained_name_or_path, revision, local_files_only)
    if config.get("trust_remote_code") is True:
        backbone = config.get("backbone")
        raise PermissionError(
            f"autotraces: checkpoint {str(pretrained_name_or_path)!r} asks to run the custom code of "
            f"backbone {backbone!r} (trust_remote_code is true in {file}); a checkpoint cannot turn that "
            "on. If you trust that backbone's code, set the key to false in the file and pass "
            "--policy.trust_remote_code=true (lerobot-train, lerobot-eval) or --trust_remote_code=true "
            "(autotraces-eval, autotraces-benchmark) on the command line."
        )


def load_weights(model_file: str | Path) -> dict[str, Tensor]:
    """The safetensors file's tensors on CPU, or an error that names the file and what is wrong with it."""
    try:
        return load_file(str(model_file), device="cpu")
    except FileNotFoundError as err:
        raise FileNotFoundError(f"autotraces: checkpoint weights {model_file} do not exist") from err
    except (SafetensorError, OSError) as err:
        raise ValueError(
            f"autotraces: checkpoint weights {model_file} are unreadable ({err}); the file is truncated or "
            "not a safetensors file: copy or download it again."
        ) from err
