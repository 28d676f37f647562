"""Reading a checkpoint's files as untrusted input: nothing in them may run code or fail without a name."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

from huggingface_hub import hf_hub_download
from huggingface_hub.errors import HfHubHTTPError, RemoteEntryNotFoundError
from lerobot.utils.constants import POLICY_POSTPROCESSOR_DEFAULT_NAME, POLICY_PREPROCESSOR_DEFAULT_NAME
from safetensors import SafetensorError
from safetensors.torch import load_file
from torch import Tensor

CONFIG_FILE = "config.json"
# The processor pipelines `make_pre_post_processors(pretrained_path=...)` rebuilds from a checkpoint.
PROCESSOR_FILES = (f"{POLICY_PREPROCESSOR_DEFAULT_NAME}.json", f"{POLICY_POSTPROCESSOR_DEFAULT_NAME}.json")
# safetensors' own bound on the JSON header; a real checkpoint's is a few hundred kB at most.
MAX_HEADER_BYTES = 100_000_000
# Bits per element of each safetensors dtype.
DTYPE_BITS = {
    "BOOL": 8,
    "U8": 8,
    "I8": 8,
    "F8_E5M2": 8,
    "F8_E4M3": 8,
    "F8_E8M0": 8,
    "F6_E2M3": 6,
    "F6_E3M2": 6,
    "F4": 4,
    "I16": 16,
    "U16": 16,
    "F16": 16,
    "BF16": 16,
    "I32": 32,
    "U32": 32,
    "F32": 32,
    "I64": 64,
    "U64": 64,
    "F64": 64,
    "C64": 64,
}


class CheckpointError(ValueError):
    """A checkpoint file that cannot be what it claims; the message names the file and the problem."""


class MissingCheckpointFile(CheckpointError, FileNotFoundError):
    """A file the checkpoint needs is not there."""


class RemoteCodeRefused(CheckpointError, PermissionError):
    """A checkpoint that asks to run a backbone's own code."""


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
        raise MissingCheckpointFile(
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
        raise CheckpointError(f"autotraces: cannot read checkpoint config {file}: {err}") from err
    if not isinstance(config, dict):
        raise CheckpointError(f"autotraces: checkpoint config {file} is not a JSON object")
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
        raise RemoteCodeRefused(
            f"autotraces: checkpoint {str(pretrained_name_or_path)!r} asks to run the custom code of "
            f"backbone {backbone!r} (trust_remote_code is true in {file}); a checkpoint cannot turn that "
            "on. If you trust that backbone's code, set the key to false in the file and pass "
            "--policy.trust_remote_code=true (lerobot-train, lerobot-eval) or --trust_remote_code=true "
            "(autotraces-eval, autotraces-benchmark) on the command line."
        )


def refuse_processor_imports(
    pretrained_name_or_path: str | Path, trust_remote_code: bool = False, revision: str | None = None
) -> None:
    """A checkpoint's saved processor steps may not name code to run unless the user trusts it.

    LeRobot rebuilds each step of `policy_preprocessor.json` / `policy_postprocessor.json` from its
    `registry_name` (a registered step) or, without one, from `class`: it imports that dotted path and calls
    it with the step's `config`, so a file naming `subprocess.Popen` runs a command. Every step LeRobot and
    AutoTraces save is registered; one that is not is refused before LeRobot reads the file, unless
    `trust_remote_code` (the user's command line, never the checkpoint) allows it.
    """
    if trust_remote_code:
        return
    for filename in PROCESSOR_FILES:
        try:
            file = checkpoint_file(pretrained_name_or_path, filename, revision)
        except MissingCheckpointFile as err:
            if isinstance(err.__cause__, RemoteEntryNotFoundError):
                continue  # a repository without it: LeRobot names the missing file if it is needed
            raise
        if not file.is_file():
            continue  # a local folder without it: LeRobot names the missing file itself
        try:
            saved = json.loads(file.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise CheckpointError(f"autotraces: cannot read processor config {file}: {err}") from err
        steps = saved.get("steps") if isinstance(saved, dict) else None
        if not isinstance(steps, list) or not all(isinstance(step, dict) for step in steps):
            raise CheckpointError(f"autotraces: processor config {file} has no list of step objects `steps`")
        for number, step in enumerate(steps):
            if "registry_name" not in step:
                raise RemoteCodeRefused(
                    f"autotraces: step {number} of {file} is no registered processor step but the import "
                    f"path {step.get('class')!r}, which LeRobot would import and call with the file's "
                    "arguments; a checkpoint cannot make that run. If you trust that code, pass "
                    "--trust_remote_code=true (autotraces-eval, autotraces-benchmark) on the command line."
                )


def _tensor_problem(name: str, entry: object, data_bytes: int) -> str | None:
    """What is wrong with one header entry of a safetensors file holding `data_bytes` after its header."""
    if not isinstance(entry, dict):
        return f"tensor {name!r} is described by {type(entry).__name__}, not an object"
    dtype, shape, offsets = entry.get("dtype"), entry.get("shape"), entry.get("data_offsets")
    if dtype not in DTYPE_BITS:
        return f"tensor {name!r} has dtype {dtype!r}, not one of safetensors' ({', '.join(DTYPE_BITS)})"
    if not isinstance(shape, list) or not all(
        isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape
    ):
        return f"tensor {name!r} has shape {shape!r}, not a list of whole numbers >= 0"
    if (
        not isinstance(offsets, list)
        or len(offsets) != 2
        or not all(isinstance(o, int) and not isinstance(o, bool) for o in offsets)
        or not 0 <= offsets[0] <= offsets[1]
    ):
        return f"tensor {name!r} has data_offsets {offsets!r}, not [begin, end] with 0 <= begin <= end"
    if offsets[1] > data_bytes:
        return (
            f"tensor {name!r} claims bytes {offsets[0]}..{offsets[1]} of the data, but the file holds "
            f"{data_bytes} bytes of data after its header"
        )
    bits = math.prod(shape) * DTYPE_BITS[dtype]
    if bits != 8 * (offsets[1] - offsets[0]):
        claimed = f"{bits // 8} bytes" if bits % 8 == 0 else f"{bits} bits"
        return (
            f"tensor {name!r} is {dtype} of shape {shape} ({claimed}), but its data_offsets "
            f"{offsets} hold {offsets[1] - offsets[0]} bytes"
        )
    return None


def check_safetensors_header(path: str | Path) -> None:
    """Refuse (CheckpointError naming the file) a safetensors file whose header does not describe what the
    file holds: read by hand before safetensors sizes anything from it, so a file claiming more than it
    holds (a 12 GB tensor in a 1 kB file) is refused without allocating."""
    path = Path(path)
    fix = "the file is truncated, damaged or not a safetensors file: copy or download it again"
    try:
        size = path.stat().st_size
        with path.open("rb") as file:
            prefix = file.read(8)
            length = struct.unpack("<Q", prefix)[0] if len(prefix) == 8 else None
            if length is None or length > MAX_HEADER_BYTES or 8 + length > size:
                header = None
            else:
                header = file.read(length)
    except FileNotFoundError as err:
        raise MissingCheckpointFile(f"autotraces: checkpoint weights {path} do not exist") from err
    except OSError as err:
        raise CheckpointError(f"autotraces: cannot read checkpoint weights {path} ({err})") from err
    where = f"autotraces: checkpoint weights {path} ({size} bytes)"
    if length is None:
        raise CheckpointError(f"{where} are too short for a safetensors header: {fix}.")
    if length > MAX_HEADER_BYTES:
        raise CheckpointError(
            f"{where} claim a header of {length} bytes, more than the {MAX_HEADER_BYTES} a safetensors "
            f"file may have: {fix}."
        )
    if header is None:
        raise CheckpointError(f"{where} claim a header of {length} bytes, past the file's end: {fix}.")
    try:
        entries = json.loads(header.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise CheckpointError(f"{where} have a header that is not JSON ({err}): {fix}.") from err
    if not isinstance(entries, dict):
        raise CheckpointError(f"{where} have a header that is not a JSON object: {fix}.")
    data_bytes = size - 8 - length
    tensors = {name: entry for name, entry in entries.items() if name != "__metadata__"}
    for name, entry in tensors.items():
        if problem := _tensor_problem(name, entry, data_bytes):
            raise CheckpointError(f"{where}: {problem}; {fix}.")
    spans = sorted(tuple(entry["data_offsets"]) for entry in tensors.values())
    total = sum(end - begin for begin, end in spans)
    if total > data_bytes:
        raise CheckpointError(
            f"{where}: its tensors claim {total} bytes in all, more than the {data_bytes} bytes of data "
            f"after its header; {fix}."
        )
    for (_, end), (begin, _) in zip(spans, spans[1:], strict=False):
        if begin < end:
            raise CheckpointError(f"{where}: two tensors claim the same bytes ({begin} < {end}); {fix}.")


def load_weights(model_file: str | Path) -> dict[str, Tensor]:
    """The safetensors file's tensors on CPU, or an error that names the file and what is wrong with it.

    The header is checked first (`check_safetensors_header`): nothing is allocated for what a file only
    claims to hold."""
    check_safetensors_header(model_file)
    try:
        return load_file(str(model_file), device="cpu")
    except FileNotFoundError as err:
        raise MissingCheckpointFile(f"autotraces: checkpoint weights {model_file} do not exist") from err
    except (SafetensorError, OSError) as err:
        raise CheckpointError(
            f"autotraces: checkpoint weights {model_file} are unreadable ({err}); the file is truncated or "
            "not a safetensors file: copy or download it again."
        ) from err
