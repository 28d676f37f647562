"""One interface over every method the evaluator compares: AutoTraces, LeRobot chunk policies, baselines."""

import logging
from abc import ABC, abstractmethod
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np
import torch
from draccus.utils import DraccusException
from lerobot.configs.policies import PreTrainedConfig
from lerobot.policies.factory import get_policy_class, make_pre_post_processors
from lerobot.utils.import_utils import register_third_party_plugins

from ..backbones import SMOLLM2_BACKBONES
from ..backbones.hub import check_family
from ..checkpoints.checkpoint_files import (
    CONFIG_FILE,
    check_safetensors_header,
    read_checkpoint_config,
    refuse_checkpoint_remote_code,
    refuse_processor_imports,
)
from ..dataset_contract import ACTION_KEY, STATE_KEY
from ..geometry import compose_actions
from ..prompting.trajectory_modes import trajectory_mode
from .baselines import BASELINES, baseline_prediction
from .metrics import EvalError

logger = logging.getLogger(__name__)


@dataclass
class HorizonPrediction:
    """Predictions of a batch at one horizon T."""

    waypoints: np.ndarray  # (B, T, 2) metres, robot frame at t
    executed: np.ndarray  # (B,) bool: exactly T points, well formed
    tokens: np.ndarray  # (B,) tokens generated per response (0 for non-generative methods)


class Predictor(ABC):
    """A method under evaluation."""

    name: str
    # Delta indices (frames) of the observations it reads; None = the current frame only.
    observation_delta_indices: list[int] | None = None
    generates_tokens: bool = False
    # What it was built for, checked against the dataset (None = takes whatever the dataset has).
    history_length: int | None = None
    state_width: int | None = None
    # Whether it is also handed each sample's dataset `index` (a ceiling that looks up what the simulator
    # knew of the frame); policies are not, so no method learns the frame's identity from it.
    reads_frame_index: bool = False
    # Whether a sample's prediction depends on nothing else in its batch nor on the random state, so the
    # input-sensitivity pass may predict a sample and its withheld copies in one call (a sampler may not).
    batch_independent: bool = False

    @abstractmethod
    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        """`batch`: observations and task of B samples (no action); one prediction per horizon."""

    def calls_per_batch(self, horizons: list[int]) -> int:
        """Trajectories produced per sample by one `predict` (one chunk serves every horizon)."""
        return 1


class BaselinePredictor(Predictor):
    batch_independent = True

    def __init__(self, name: str, history_length: int):
        self.name = name
        self.history_length = history_length
        self.state_width = 2 * history_length + 2

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        state = batch[STATE_KEY].float().numpy()
        state = state[:, -1] if state.ndim == 3 else state
        size = state.shape[0]
        longest = baseline_prediction(self.name, state, self.history_length, max(horizons))
        return {
            h: HorizonPrediction(longest[:, :h], np.ones(size, dtype=bool), np.zeros(size, dtype=int))
            for h in horizons
        }


def method_name(config: PreTrainedConfig) -> str:
    """How reports name a checkpoint: its policy type, and for AutoTraces its trajectory mode."""
    return config.type if config.type != "autotraces" else f"autotraces-{config.trajectory_mode}"


def load_policy_config(
    path: str | Path,
    device: str = "cpu",
    trust_remote_code: bool = False,
    overrides: dict[str, Any] | None = None,
) -> PreTrainedConfig:
    """The checkpoint's config alone: enough to refuse a mismatched dataset before loading any weights.

    `overrides`: config fields set for this evaluation only (e.g. a Diffusion checkpoint sampled with
    {noise_scheduler_type: DDIM, num_inference_steps: 10}); the checkpoint on disk is left as it is.
    """
    register_third_party_plugins()
    config = _read_checkpoint_config(path)
    config.device = device
    if hasattr(config, "trust_remote_code"):
        config.trust_remote_code = trust_remote_code  # the user's word, never the checkpoint's
    known = {f.name for f in fields(config)}
    for key, value in (overrides or {}).items():
        if key not in known:
            raise EvalError(
                f"{path}: a {config.type} policy config has no field {key!r} to override at evaluation."
            )
        setattr(config, key, value)
    if config.type == "autotraces":
        _check_backbone(path, config)
    refuse_processor_imports(path, trust_remote_code)
    local = Path(path)
    for weights in sorted(local.glob("*.safetensors")) if local.is_dir() else ():
        check_safetensors_header(weights)  # before anything is sized by what a file claims to hold
    return config


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    cause = err.__cause__
    if isinstance(err, DraccusException) and cause is not None:  # draccus wraps a config's own refusal
        text = f"{text}: {' '.join(str(cause).split())}"
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


def _read_checkpoint_config(path: str | Path) -> PreTrainedConfig:
    """The checkpoint's config.json parsed as LeRobot does, or EvalError naming the checkpoint and what is
    wrong (no such folder, no config.json, not JSON, an unknown policy type, a field out of range)."""
    local = Path(path)
    text = str(path)
    if local.exists() and not local.is_dir():
        raise EvalError(f"--policy.path={path} is a file, not a checkpoint folder (config.json, weights).")
    hub_id = text.count("/") <= 1 and not text.startswith(("/", ".", "~"))
    if not local.exists() and not hub_id:
        raise EvalError(
            f"--policy.path={path}: no such checkpoint folder (nor a Hub id, which is owner/name)."
        )
    saved = None
    if local.is_dir():  # refuses a missing, unreadable or non-object config.json by name
        saved = read_checkpoint_config(local)[1].get("type")
    if saved == "autotraces":
        refuse_checkpoint_remote_code(path)  # said first: a checkpoint cannot ask to run code
    try:
        return PreTrainedConfig.from_pretrained(path)
    except (OSError, ValueError, KeyError, DraccusException) as err:
        kind = f"{saved} " if isinstance(saved, str) else ""
        raise EvalError(
            f"--policy.path={path}: cannot read the {kind}checkpoint's {CONFIG_FILE} ({_one_line(err)})."
        ) from err


def _check_backbone(path: str | Path, config: PreTrainedConfig) -> None:
    """Refuse, before any weight is read, an AutoTraces checkpoint whose backbone (a hub id or folder it
    names) cannot be loaded: reads only the backbone's config.json."""
    name = config.backbone
    if name == "tiny" or name in SMOLLM2_BACKBONES:
        return
    try:
        check_family(
            name,
            revision=config.backbone_revision,
            local_files_only=False,
            trust_remote_code=config.trust_remote_code,
        )
    except (OSError, ValueError) as err:  # PermissionError (custom code) is an OSError
        raise EvalError(
            f"--policy.path={path}: its backbone {name!r} cannot be loaded: {' '.join(str(err).split())}"
        ) from err


def preprocessor_overrides(config: PreTrainedConfig, device: str) -> dict[str, dict[str, Any]]:
    """Overrides for a checkpoint's saved preprocessor: the device and, for AutoTraces, the prompt step's
    `inference_horizon`, which the saved step keeps from training; without it an evaluation-time
    `inference_horizon` would not reach the prompts (and the policy would refuse them)."""
    overrides: dict[str, dict[str, Any]] = {"device_processor": {"device": device}}
    if config.type == "autotraces":
        overrides["autotraces_prompt"] = {"inference_horizon": config.inference_horizon}
    return overrides


def expected_state(config: PreTrainedConfig) -> tuple[int | None, int | None]:
    """(history_length L, `observation.state` width 2L+2) the checkpoint was trained on; None if unknown."""
    state = config.input_features.get(STATE_KEY) if config.input_features else None
    width = int(state.shape[0]) if state is not None and len(state.shape) == 1 else None
    history = getattr(config, "history_length", None)
    if history is None and width is not None:
        history = width // 2 - 1
    return (None if history is None else int(history)), width


class PolicyPredictor(Predictor):
    """Any LeRobot policy checkpoint whose `action` follows the dataset contract, with its processors."""

    def __init__(
        self,
        path: str | Path,
        device: str = "cpu",
        trust_remote_code: bool = False,
        config: PreTrainedConfig | None = None,
        overrides: dict[str, Any] | None = None,
    ):
        if config is None:
            config = load_policy_config(path, device, trust_remote_code, overrides)
        action = config.output_features.get(ACTION_KEY)
        if action is None or tuple(action.shape) != (3,):
            shape = None if action is None else tuple(action.shape)
            raise EvalError(
                f"{path}: the policy's '{ACTION_KEY}' has shape {shape}; the dataset contract needs (3,) = "
                "(dx, dy, dyaw) per step, so its output cannot be composed into waypoints."
            )
        self.policy = get_policy_class(config.type).from_pretrained(path, config=config)
        self.policy.eval()
        self.pre, self.post = make_pre_post_processors(
            config, pretrained_path=str(path), preprocessor_overrides=preprocessor_overrides(config, device)
        )
        self.name = method_name(config)
        self.config = config
        self.observation_delta_indices = config.observation_delta_indices
        is_autotraces = config.type == "autotraces"
        self.generates_tokens = is_autotraces and trajectory_mode(config.trajectory_mode).generates_tokens
        self.history_length, self.state_width = expected_state(config)
        # AutoTraces decodes greedily and ACT's decoder reads no latent sample at inference; other
        # policies (Diffusion, flow matching) draw noise per batch.
        self.batch_independent = config.type in ("autotraces", "act")

    def predict(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        if self.config.type == "autotraces":
            return self._predict_autotraces(batch, horizons)
        with torch.no_grad():
            chunk = self.policy.predict_action_chunk(self.pre(dict(batch)))
            chunk = self.post(chunk).float().cpu()
        if chunk.ndim != 3 or chunk.shape[-1] != 3:
            raise ValueError(f"{self.name} returned actions of shape {tuple(chunk.shape)}, not (B, T, 3).")
        waypoints = compose_actions(chunk)[..., :2].numpy()
        size = waypoints.shape[0]
        out = {}
        for h in horizons:
            if h > waypoints.shape[1]:
                raise ValueError(
                    f"{self.name} predicts {waypoints.shape[1]} steps per chunk; horizon {h} needs {h}."
                )
            out[h] = HorizonPrediction(waypoints[:, :h], np.ones(size, dtype=bool), np.zeros(size, dtype=int))
        return out

    def calls_per_batch(self, horizons: list[int]) -> int:
        return len(horizons) if self.config.type == "autotraces" else 1

    def _predict_autotraces(self, batch: dict, horizons: list[int]) -> dict[int, HorizonPrediction]:
        """AutoTraces is asked for each horizon in its prompt (one generation per horizon)."""
        out = {}
        size = batch[STATE_KEY].shape[0]
        for h in horizons:
            encoded = self.pre({**batch, "info": {"horizon": torch.full((size,), h)}})
            prediction = self.policy.predict_trajectory(encoded)
            out[h] = HorizonPrediction(
                prediction.waypoints[:, :h].numpy(),
                prediction.executed.numpy(),
                prediction.num_tokens.numpy(),
            )
        return out


def make_predictor(
    policy_path: str | None,
    baseline: str | None,
    history_length: int,
    device: str,
    trust_remote_code: bool = False,
    config: PreTrainedConfig | None = None,
) -> Predictor:
    """The method named on the command line: a checkpoint path / hub id, or a built-in baseline.

    `config`: the checkpoint's config when already read (evaluate checks it against the dataset first).
    """
    if (policy_path is None) == (baseline is None):
        raise EvalError("give exactly one of --policy.path=CHECKPOINT or --baseline=NAME.")
    if baseline is not None:
        if baseline not in BASELINES:
            raise EvalError(f"unknown baseline {baseline!r}; choose one of {sorted(BASELINES)}.")
        return BaselinePredictor(baseline, history_length)
    return PolicyPredictor(policy_path, device, trust_remote_code, config)
