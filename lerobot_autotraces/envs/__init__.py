"""The synthetic world as a closed-loop social-navigation benchmark (README: closed loop).

social_nav_env (`SocialNavEnv`: gymnasium) <- motion (commanded motions the robot can drive), route (the
state's goal), observation (camera and state in the dataset contract), social_metrics (per-episode
metrics and the episode log), top_down (render); configuration_social_nav registers the lerobot-eval
type `autotraces_social_nav`, and importing this package registers it (and the gymnasium id).
"""

import gymnasium as gym

from .configuration_social_nav import GYM_ID, AutoTracesSocialNavEnv, check_policy_features
from .social_metrics import EpisodeLog, episode_metrics
from .social_nav_env import SocialNavEnv

if GYM_ID not in gym.registry:
    gym.register(id=GYM_ID, entry_point="lerobot_autotraces.envs.social_nav_env:SocialNavEnv")

__all__ = ["AutoTracesSocialNavEnv", "EpisodeLog", "SocialNavEnv", "check_policy_features", "episode_metrics"]
