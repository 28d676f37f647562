"""Closed-loop environment speed on one core: simulation + rendering per step, the policy excluded.

    python benchmarks/env_speed.py --steps=300 --output=outputs/benchmarks/env_speed.json

Drives `SocialNavEnv` of each family with a fixed stand-in for a policy (straight at the state's goal, at
most 1 m per step) and times `step` (1 s: 20 world steps of robot and social-force pedestrians, the
contract camera frame rendered at the raw format's size and cropped / resized, the state's goal, the
running metrics) apart from `reset` (scene, renderer, route fields), which a new episode pays once.
The goal is at least 50 steps per second.
"""

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # before numpy and torch load their thread pools

import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from lerobot_autotraces.cli import command  # noqa: E402
from lerobot_autotraces.envs import SocialNavEnv  # noqa: E402
from lerobot_autotraces.world.scenes import FAMILIES  # noqa: E402


def towards_goal(observation: dict) -> np.ndarray:
    goal = observation["agent_pos"][-2:].astype(np.float64)
    return np.array([*(goal * min(1.0, 1.0 / max(np.linalg.norm(goal), 1e-9))), 0.0], np.float32)


def measure(family: str, steps: int, seed: int) -> dict:
    """Seconds in `step` and in `reset` over `steps` steps of consecutive seeded episodes."""
    env = SocialNavEnv(family)
    step_s = reset_s = 0.0
    episodes = done = 0
    for _ in range(steps):
        if episodes == 0 or done:
            start = time.perf_counter()
            observation, _ = env.reset(seed=seed + episodes)
            reset_s += time.perf_counter() - start
            episodes += 1
        action = towards_goal(observation)
        start = time.perf_counter()
        observation, _, terminated, truncated, _ = env.step(action)
        step_s += time.perf_counter() - start
        done = terminated or truncated
    return {
        "steps": steps,
        "episodes": episodes,
        "steps_per_s": steps / step_s,
        "step_ms": 1000 * step_s / steps,
        "reset_s": reset_s / episodes,
        "steps_per_s_with_resets": steps / (step_s + reset_s),
    }


@dataclass
class EnvSpeedConfig:
    # Scene families timed, comma-separated.
    families: str = ",".join(FAMILIES)
    # Timed steps per family.
    steps: int = 300
    # Seed of the first episode.
    seed: int = 1000
    # Where the JSON of the results is written.
    output: str = "outputs/benchmarks/env_speed.json"


@command("env_speed")
def main(args: EnvSpeedConfig) -> None:
    families = [name.strip() for name in args.families.split(",") if name.strip()]
    per_family = {family: measure(family, args.steps, args.seed) for family in families}
    total_steps = sum(r["steps"] for r in per_family.values())
    total_s = sum(r["steps"] * r["step_ms"] / 1000 for r in per_family.values())
    result = {
        "machine": f"{platform.machine()} {os.cpu_count()} CPUs, {platform.platform()}",
        "threads": 1,
        "steps_per_s": total_steps / total_s,
        "goal_steps_per_s": 50,
        "families": per_family,
    }
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    Path(args.output).write_text(json.dumps(result, indent=2))
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
