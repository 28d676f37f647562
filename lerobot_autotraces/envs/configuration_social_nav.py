"""`--env.type=autotraces_social_nav`: the closed-loop social-navigation environment for lerobot-eval.

    lerobot-eval --policy.path=CKPT --env.type=autotraces_social_nav --env.task=office \
        --eval.n_episodes=20 --eval.batch_size=4 --seed=1000 --output_dir=OUT

lerobot-eval seeds episode k of a run with --seed + k, and the seed is the scene's: the same command gives
the same episodes. The scenes are drawn directly from those seeds, so they are not the `autotraces-world`
corpus's (whose episodes derive their seeds from (corpus seed, index)): every episode is a new scene.

The settings that size memory or time have documented ranges (`ENV_SETTING_RANGES`: fps 1-20, history
1-64, image 8-4096 pixels a side, episode_time_s in (0, 3600] s, ...; `--eval.batch_size` 1-MAX_ENVS
environments); a value outside is refused when the config is built, naming `--env.<field>` and its range.
"""

import json
import logging
from dataclasses import dataclass, field
from functools import partial

import gymnasium as gym
from lerobot.configs import FeatureType, PolicyFeature, parser
from lerobot.configs.policies import PreTrainedConfig
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import FreezeAfterEpisodeEnd, env_to_policy_features
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE

from lerobot_autotraces.world.configuration_world import FORMATS, MOUNT_HEIGHT_M
from lerobot_autotraces.world.scenes import FAMILIES

from .social_nav_env import ENV_SETTING_RANGES, SocialNavEnv, check_env_settings

logger = logging.getLogger(__name__)

ENV_TYPE = "autotraces_social_nav"
GYM_ID = "autotraces/SocialNav-v0"
# Most environments one vector env holds (--eval.batch_size): each renders its own camera.
MAX_ENVS = 256


class _FreezeFinished(FreezeAfterEpisodeEnd):
    """LeRobot's wrapper that stops simulating a finished sub-env (the vector env's autoreset would run a
    whole extra episode that the rollout discards) until lerobot-eval's next rollout; an explicit seed
    also starts a new episode, for callers outside lerobot-eval."""

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._frozen = None
        return super().reset(seed=seed, options=options)


def _make_env(kwargs: dict) -> gym.Env:
    return _FreezeFinished(SocialNavEnv(**kwargs))


@EnvConfig.register_subclass(ENV_TYPE)
@dataclass
class AutoTracesSocialNavEnv(EnvConfig):
    # Scene family: corridor, plaza, office or street.
    task: str = "office"
    # Policy steps per second: the dataset's frame rate (one waypoint per frame).
    fps: int = 1
    # Past waypoints L in observation.state, as in the training data.
    history_length: int = 8
    # Camera frame width and height (pixels), as in the training data.
    image_width: int = 160
    image_height: int = 120
    # An episode is truncated after this long (s), in (0, 3600]: the world's own episode limit.
    episode_time_s: float = 120.0
    # The state's goal lies this far ahead (s) along the route, as the converter's goal_horizon_s ...
    goal_horizon_s: float = 30.0
    # ... at this speed (m/s): the world's expert drives 0.95-1.19 m/s on average.
    route_speed_mps: float = 1.1
    # Camera of the raw recordings the policy was trained on: scand, recon or gnm ...
    raw_format: str = "scand"
    # ... mounted on this robot (spot 0.75 m, jackal 0.5 m high).
    robot: str = "spot"
    # What render() returns (lerobot-eval's videos): the top-down view beside the camera.
    render_mode: str = "rgb_array"
    # Observation and action features, in the environment's keys (set from the fields above).
    features: dict[str, PolicyFeature] = field(default_factory=dict)
    # Environment key -> policy key.
    features_map: dict[str, str] = field(
        default_factory=lambda: {
            ACTION: ACTION,
            "agent_pos": OBS_STATE,
            "pixels/front": f"{OBS_IMAGES}.front",
        }
    )

    def __post_init__(self) -> None:
        for name, value, known in (
            ("task", self.task, FAMILIES),
            ("raw_format", self.raw_format, FORMATS),
            ("robot", self.robot, MOUNT_HEIGHT_M),
        ):
            if value not in known:
                raise ValueError(f"--env.{name}={value!r} is not one of {', '.join(known)}")
        check_env_settings({name: getattr(self, name) for name in ENV_SETTING_RANGES}, where="--env.")
        self.features = {
            ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(3,)),
            "agent_pos": PolicyFeature(type=FeatureType.STATE, shape=(2 * self.history_length + 2,)),
            "pixels/front": PolicyFeature(
                type=FeatureType.VISUAL, shape=(self.image_height, self.image_width, 3)
            ),
        }

    @property
    def package_name(self) -> str:
        return "lerobot_autotraces.envs"

    @property
    def gym_id(self) -> str:
        return GYM_ID

    @property
    def gym_kwargs(self) -> dict:
        return {
            "family": self.task,
            "fps": self.fps,
            "history_length": self.history_length,
            "image_size": (self.image_width, self.image_height),
            "episode_time_s": self.episode_time_s,
            "goal_horizon_s": self.goal_horizon_s,
            "route_speed_mps": self.route_speed_mps,
            "raw_format": self.raw_format,
            "robot": self.robot,
            "render_mode": self.render_mode,
        }

    def create_envs(
        self, n_envs: int, use_async_envs: bool = False
    ) -> dict[str, dict[int, gym.vector.VectorEnv]]:
        """One vector env of `n_envs` (--eval.batch_size) sub-envs: in this process, or with
        --eval.use_async_envs=true one process each."""
        if isinstance(n_envs, bool) or not isinstance(n_envs, int) or not 1 <= n_envs <= MAX_ENVS:
            raise ValueError(f"--eval.batch_size must be a whole number in [1, {MAX_ENVS}], got {n_envs!r}.")
        fns = [partial(_make_env, self.gym_kwargs)] * n_envs
        mode = gym.vector.AutoresetMode.NEXT_STEP
        if use_async_envs and n_envs > 1:
            vector = gym.vector.AsyncVectorEnv(fns, context="forkserver", autoreset_mode=mode)
        else:
            vector = gym.vector.SyncVectorEnv(fns, autoreset_mode=mode)
        return {self.type: {0: vector}}

    def get_env_processors(self):
        """Identity pipelines; first, in lerobot-eval, the policy's inputs are checked against the
        environment's (lerobot-eval would otherwise fail on a shape deep inside the model)."""
        policy_features, rename_map = _cli_policy_inputs()
        if policy_features is not None:
            check_policy_features(policy_features, env_to_policy_features(self), rename_map)
        return super().get_env_processors()


def check_policy_features(
    policy_features: dict[str, PolicyFeature],
    env_features: dict[str, PolicyFeature],
    rename_map: dict[str, str] | None = None,
) -> None:
    """ValueError naming every policy input the environment does not give with the same shape
    (`env_features` in policy keys, images channel-first; `rename_map` renames environment keys)."""
    given = {
        (rename_map or {}).get(key, key): ft
        for key, ft in env_features.items()
        if ft.type is not FeatureType.ACTION
    }
    problems = []
    for key, ft in policy_features.items():
        wanted = tuple(ft.shape)
        if key not in given:
            problems.append(f"{key} {wanted}: the environment gives no such key")
        elif wanted != tuple(given[key].shape):
            problems.append(
                f"{key}: the policy expects {wanted}, the environment gives {tuple(given[key].shape)}"
            )
    if problems:
        offered = ", ".join(f"{key} {tuple(ft.shape)}" for key, ft in given.items())
        raise ValueError(
            f"The policy's input features do not match the {ENV_TYPE} environment's ({offered}): "
            + "; ".join(problems)
            + ". Set --env.history_length, --env.image_width and --env.image_height to the training data's "
            "(or map keys with --rename_map)."
        )


def _cli_policy_inputs() -> tuple[dict[str, PolicyFeature] | None, dict[str, str] | None]:
    """The input features of the policy lerobot-eval was given (--policy.path) and its --rename_map, read
    from the command line as lerobot-eval's own config does; (None, None) outside such a command."""
    path = parser.get_path_arg("policy")
    if path is None:
        return None, None
    raw_map = parser.parse_arg("rename_map")
    try:
        rename_map = json.loads(raw_map) if raw_map else None
        features = PreTrainedConfig.from_pretrained(path).input_features
    except Exception as err:  # a rename map or config this cannot read: lerobot-eval reports its own errors
        logger.warning("Not checking the policy's input features against the environment's: %s", err)
        return None, None
    return features, rename_map
