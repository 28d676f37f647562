"""Who drives a closed-loop episode: any LeRobot checkpoint, a fitted ceiling, or a reference that needs no
training.

Every driver answers a batch of environment observations with one (dx, dy, dyaw) motion per environment,
through the same interface, so all methods run under the same rules on the same seeded episodes.
"""

from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from lerobot.envs.utils import env_to_policy_features, preprocess_observation
from lerobot.policies.factory import get_policy_class, make_pre_post_processors

from ..ceilings.ceiling_fit import is_ceiling, load_ceiling
from ..ceilings.privileged_perception import env_perception
from ..envs import AutoTracesSocialNavEnv, SocialNavEnv, check_policy_features
from ..geometry import compose_actions, split_state
from .metrics import EvalError
from .predictors import load_policy_config, method_name, preprocessor_overrides

# Cruise speed of straight_to_goal (m/s): the world's expert drives 0.95-1.19 m/s on average.
CRUISE_SPEED_MPS = 1.1
REFERENCES = ("expert", "straight_to_goal", "constant_velocity")


class Driver(Protocol):
    name: str

    def reset(self) -> None: ...

    def act(self, observation: dict, envs: list[SocialNavEnv]) -> np.ndarray: ...


def _motion_to(points: np.ndarray) -> np.ndarray:
    """(B, 3) motions to `points` (B, 2) in the robot frame, facing along the way (as the data's actions)."""
    heading = np.arctan2(points[:, 1], points[:, 0])
    moving = np.linalg.norm(points, axis=1) > 1e-6
    return np.stack([points[:, 0], points[:, 1], np.where(moving, heading, 0.0)], axis=1).astype(np.float32)


def steer_towards(waypoints: np.ndarray, waypoint: int) -> np.ndarray:
    """(B, 2) points one step ahead: along the arc that leaves the robot's heading and passes through
    waypoint `waypoint` (1-based) of `waypoints` (B, T, 2), as far along it as the first waypoint lies
    (pure pursuit with that waypoint as the look-ahead point). Waypoint 1 gives the first waypoint back;
    a look-ahead point behind the robot falls back to it."""
    first = waypoints[:, 0]
    if waypoint == 1:
        return first
    ahead = waypoints[:, waypoint - 1]
    length = np.linalg.norm(first, axis=1)
    curvature = 2 * ahead[:, 1] / np.maximum((ahead**2).sum(axis=1), 1e-12)
    angle = curvature * length
    straight = np.abs(angle) < 1e-9
    safe = np.where(straight, 1.0, curvature)
    x = np.where(straight, length, np.sin(angle) / safe)
    y = np.where(straight, 0.0, (1 - np.cos(angle)) / safe)
    return np.where((ahead[:, 0] > 0)[:, None], np.stack([x, y], axis=1), first)


class ReferenceDriver:
    """expert: the world's planner (sees the map and every person); straight_to_goal: at cruise speed
    towards the state's goal; constant_velocity: repeat the last step's motion (from rest it stays put)."""

    def __init__(self, name: str, history_length: int) -> None:
        if name not in REFERENCES:
            raise EvalError(f"unknown closed-loop reference {name!r}; choose one of {', '.join(REFERENCES)}.")
        self.name, self.history_length = name, history_length

    def reset(self) -> None:
        pass

    def act(self, observation: dict, envs: list[SocialNavEnv]) -> np.ndarray:
        if self.name == "expert":
            return np.stack([env.expert_action() for env in envs])
        history, goal = split_state(observation["agent_pos"].astype(np.float64), self.history_length)
        if self.name == "constant_velocity":
            return _motion_to(-history[:, -1])
        distance = np.linalg.norm(goal, axis=1, keepdims=True)
        step = np.minimum(distance, CRUISE_SPEED_MPS / envs[0].fps)
        return _motion_to(goal / np.maximum(distance, 1e-9) * step)


class CeilingDriver:
    """A ceiling `autotraces-ceiling` saved: each step it predicts the next waypoints from the state (and,
    for the privileged ceiling, the simulator's perception of the moment, read from the environment) and
    drives one step towards waypoint `steer_waypoint` (`steer_towards`; 1: to the first), facing along the
    way."""

    def __init__(self, folder: str | Path, history_length: int, steer_waypoint: int = 1) -> None:
        self.ceiling = load_ceiling(folder)
        if self.ceiling.history_length != history_length:
            raise EvalError(
                f"{folder}: the ceiling reads {self.ceiling.history_length} past waypoints and the "
                f"closed-loop environment gives {history_length}: fit it on recordings of {history_length}."
            )
        if not 1 <= steer_waypoint <= self.ceiling.model.horizon:
            raise EvalError(
                f"--closed_loop.steer_waypoint={steer_waypoint}: {folder} predicts waypoints 1 to "
                f"{self.ceiling.model.horizon}."
            )
        self.name, self.steer_waypoint = self.ceiling.name, steer_waypoint

    def reset(self) -> None:
        pass

    def act(self, observation: dict, envs: list[SocialNavEnv]) -> np.ndarray:
        inputs = observation["agent_pos"].astype(np.float32)
        if self.ceiling.privileged:
            seen = [env_perception(env) for env in envs]
            inputs = np.concatenate([inputs, np.stack(seen)], axis=1)
        with torch.no_grad():
            waypoints = self.ceiling.model(torch.from_numpy(inputs)).numpy()
        return _motion_to(steer_towards(waypoints.astype(np.float64), self.steer_waypoint))


class PolicyDriver:
    """A LeRobot checkpoint with its saved processors, called as lerobot-eval calls it: `reset()` per
    episode, then `select_action` on one observation per step. With `steer_waypoint` > 1 it predicts the
    whole chunk every step instead and drives one step towards that waypoint of it (`steer_towards`)."""

    def __init__(
        self,
        path: str | Path,
        device: str,
        trust_remote_code: bool,
        env_features: dict,
        n_action_steps: int | None = None,
        overrides: dict | None = None,
        steer_waypoint: int = 1,
    ) -> None:
        if steer_waypoint != 1 and n_action_steps not in (None, 1):
            raise EvalError(
                f"--closed_loop.steer_waypoint={steer_waypoint} re-plans at every step: it cannot execute "
                f"--closed_loop.n_action_steps={n_action_steps} motions of each plan."
            )
        if n_action_steps is not None:  # one more evaluation-only field, refused where the policy lacks it
            overrides = {**(overrides or {}), "n_action_steps": n_action_steps}
        config = load_policy_config(path, device, trust_remote_code, overrides)
        if steer_waypoint != 1 and config.type == "diffusion":
            raise EvalError(
                f"--closed_loop.steer_waypoint={steer_waypoint}: a diffusion policy predicts its chunk from "
                "the observation queue only select_action fills; steer with the first waypoint (1)."
            )
        horizon = getattr(config, "inference_horizon", None) or getattr(config, "chunk_size", None)
        if horizon is not None and not 1 <= steer_waypoint <= horizon:
            raise EvalError(
                f"--closed_loop.steer_waypoint={steer_waypoint}: {path} predicts waypoints 1 to {horizon}."
            )
        try:
            check_policy_features(config.input_features, env_features)
        except ValueError as err:
            raise EvalError(str(err)) from err
        self.policy = get_policy_class(config.type).from_pretrained(path, config=config).eval()
        self.pre, self.post = make_pre_post_processors(
            config, pretrained_path=str(path), preprocessor_overrides=preprocessor_overrides(config, device)
        )
        self.name = method_name(config)
        self.config, self.steer_waypoint = config, steer_waypoint

    def reset(self) -> None:
        self.policy.reset()
        self.pre.reset()
        self.post.reset()

    def act(self, observation: dict, envs: list[SocialNavEnv]) -> np.ndarray:
        batch = preprocess_observation(observation)
        batch["task"] = [env.task_description for env in envs]
        with torch.inference_mode():
            if self.steer_waypoint == 1:
                return self.post(self.policy.select_action(self.pre(batch))).float().cpu().numpy()
            chunk = self.post(self.policy.predict_action_chunk(self.pre(batch)))
            waypoints = compose_actions(chunk.double().cpu())[..., :2].numpy()
        return _motion_to(steer_towards(waypoints, self.steer_waypoint))


def make_driver(
    method: str,
    env_cfg: AutoTracesSocialNavEnv,
    device: str = "cpu",
    trust_remote_code: bool = False,
    n_action_steps: int | None = None,
    overrides: dict | None = None,
    steer_waypoint: int = 1,
) -> Driver:
    """The driver `method` names: a reference (`REFERENCES`), a ceiling folder, or a LeRobot checkpoint
    (a folder or a Hub id), checked against the environment `env_cfg` describes."""
    if method not in REFERENCES and is_ceiling(method):
        return CeilingDriver(method, env_cfg.history_length, steer_waypoint)
    if method in REFERENCES:
        if steer_waypoint != 1:
            raise EvalError(f"--closed_loop.steer_waypoint={steer_waypoint}: {method} predicts no waypoints.")
        return ReferenceDriver(method, env_cfg.history_length)
    features = env_to_policy_features(env_cfg)
    steps, steer = n_action_steps, steer_waypoint
    return PolicyDriver(method, device, trust_remote_code, features, steps, overrides, steer)


def stack_observations(observations: list[dict]) -> dict:
    """One batch of the environments' observations, as a vector environment gives them."""
    return {
        "pixels": {"front": np.stack([o["pixels"]["front"] for o in observations])},
        "agent_pos": np.stack([o["agent_pos"] for o in observations]),
    }
