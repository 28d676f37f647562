"""`autotraces-takeover`: the expert's way back from the states a driver leads the robot into, written as
`autotraces-world` recordings.

A policy trained on the expert's recordings leaves the expert's states after its first mistake, and no
recording shows it the way back (covariate shift). DAgger (Ross et al., AISTATS 2011) lets the policy
drive and asks the expert what to do where it went. Here a driver (a LeRobot checkpoint, a fitted ceiling
or a reference) drives a closed-loop episode of each corpus scene; at the takeover the world's planner
takes the wheel from exactly that state (the robot's motion, the goals reached, every person and the
noise stream) and drives on to the goal. The recording starts at the takeover, so every stored motion is
one the expert drove (the dataset contract) and each recording opens where the driver had gone. A SCAND
bag also holds the driver's last `lead_in_s` of odometry before its first image, so the converter gives the
first frames the history the driver really had (its motion is history only, never an `action`).

    autotraces-takeover --driver=outputs/train/ckpt/pretrained_model --output_dir=raw/takeover \
        --episodes=48 --families=corridor,plaza,street --seed=20000

The takeover comes at a time drawn from [takeover_min_s, takeover_max_s] (from (seed, episode)), or
`backoff_s` before the driver's drive ended (a contact or the goal), whichever is first. With
`takeover_every_s` the driver drives on and the expert takes over every so many seconds of its drive (and
`backoff_s` before its end), one recording `<file>_<k>` of `max_duration_s` each: an expert label on every
state the driver visits, each with the driver's real history, as DAgger's per-state labels are. The manifest
records per recording the driver, how long it drove and the world state it handed over, so the recording
can be simulated again (`SimulationStart.from_json`; the privileged ceiling does). Only the SCAND, RECON
and GNM writers of `autotraces-world` are used: the converter reads these recordings like any other.
"""

import logging
import time
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
import torch

from ..cli import command
from ..envs import AutoTracesSocialNavEnv, SocialNavEnv
from ..eval.closed_loop_drivers import REFERENCES, Driver, make_driver, stack_observations
from ..eval.metrics import EvalError
from .configuration_world import TAKEOVER_RANGES, TakeoverConfig, WorldError, recording_robot
from .export import prepare_output, write_episodes, write_manifest, write_recording
from .scenes import Scene, episode_scene
from .simulate import Episode, SimulationStart, simulate

logger = logging.getLogger(__name__)

# The random stream of the takeover times (the scene and the pedestrians have their own).
TAKEOVER_STREAM = 7


def driver_env(cfg: TakeoverConfig, family: str, index: int) -> AutoTracesSocialNavEnv:
    """The closed-loop environment the driver drives in: the recording's scene family, robot and format,
    with the history length the driver reads."""
    robot = recording_robot(cfg, index)
    return AutoTracesSocialNavEnv(
        task=family, history_length=cfg.history_length, raw_format=cfg.format, robot=robot
    )


@dataclass(frozen=True)
class Takeover:
    """Where the expert took the wheel: after how long, in which state."""

    # Time the driver drove (s).
    driven_s: float
    # Whether the driver's drive ended before the drawn takeover time (contact or goal).
    drive_ended: bool
    # The world state handed over.
    start: SimulationStart
    # (M, 3) the driver's poses at the world steps before the takeover (the last `lead_in_s`).
    lead_poses: np.ndarray


def takeover_steps(cfg: TakeoverConfig, planned: int, driven: int, ended: bool, fps: int) -> list[int]:
    """The driver's steps at which the expert takes over: the drawn time `planned` (one takeover) or every
    `takeover_every_s` from `takeover_min_s`, cut `backoff_s` before the end of a drive that ended after
    `driven` steps (contact or goal), that moment included."""
    last = max(0, driven - max(1, round(cfg.backoff_s * fps))) if ended else planned
    if not cfg.takeover_every_s:
        return [last]
    every = max(1, round(cfg.takeover_every_s * fps))
    steps = list(range(round(cfg.takeover_min_s * fps), last + 1, every))
    return steps + [last] if ended and last not in steps else steps or [last]


def drive_to_takeovers(cfg: TakeoverConfig, driver: Driver, scene: Scene, index: int) -> list[Takeover]:
    """Let `driver` drive recording `index`'s scene until its (last) takeover; the states the expert goes
    on from."""
    env_cfg = driver_env(cfg, scene.family, index)
    env = SocialNavEnv(**env_cfg.gym_kwargs)
    planned_s = np.random.default_rng([cfg.seed, index, TAKEOVER_STREAM]).uniform(
        cfg.takeover_min_s, cfg.takeover_max_s
    )
    planned = round((cfg.takeover_max_s if cfg.takeover_every_s else planned_s) * env.fps)
    observation, _ = env.reset(options={"scene": scene})
    # A sampling driver (Diffusion) draws the same noise whichever worker drives the episode.
    torch.manual_seed(int(np.random.default_rng([cfg.seed, index, TAKEOVER_STREAM, 1]).integers(2**31)))
    driver.reset()
    starts = [env.simulation_start()]  # one per step, before the step that ends the drive
    ended = False
    while len(starts) <= planned:
        action = driver.act(stack_observations([observation]), [env])[0]
        observation, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            ended = True
            break
        starts.append(env.simulation_start())
    dt = env.settings.dt_s
    log = env.episode_log().robot
    takeovers = []
    for step in takeover_steps(cfg, planned, len(starts), ended, env.fps):
        row = step * round(1.0 / (env.fps * dt))  # the takeover pose in the log of every world step
        lead = log[max(0, row - round(cfg.lead_in_s / dt)) : row]
        takeovers.append(Takeover(step / env.fps, ended, starts[step], lead))
    return takeovers


def takeover_episodes(
    cfg: TakeoverConfig, driver: Driver, index: int
) -> list[tuple[Episode, dict[str, Any], np.ndarray]]:
    """Recording `index`'s takeovers: per takeover, the expert's drive from the driver's state, its
    manifest entry and the driver's lead-in poses."""
    scene = episode_scene(cfg.family_list, cfg.seed, index)
    recordings = []
    for part, takeover in enumerate(drive_to_takeovers(cfg, driver, scene, index)):
        episode = simulate(scene, cfg.simulation(), takeover.start)
        entry = {
            "takeover": {
                "driver": driver.name,
                "driven_s": takeover.driven_s,
                "drive_ended": takeover.drive_ended,
                "lead_in_s": round(len(takeover.lead_poses) * episode.dt_s, 6),
                "start": takeover.start.to_json(),
                **({"part": part} if cfg.takeover_every_s else {}),
            }
        }
        recordings.append((episode, entry, takeover.lead_poses))
    return recordings


def _driver(cfg: TakeoverConfig) -> Driver:
    try:
        return make_driver(
            cfg.driver, driver_env(cfg, cfg.family_list[0], 0), cfg.device, cfg.trust_remote_code
        )
    except EvalError as err:
        raise WorldError(
            f"--driver={cfg.driver} is neither a reference ({', '.join(REFERENCES)}), a ceiling folder nor a "
            f"checkpoint that loads: {err}"
        ) from err


# Each worker process's own driver (a checkpoint's weights are loaded once per process, not per episode).
_WORKER_DRIVER: list[Driver] = []


def _start_worker(cfg: TakeoverConfig) -> None:
    cv2.setNumThreads(1)  # the workers already use every core
    torch.set_num_threads(1)
    _WORKER_DRIVER.append(_driver(cfg))


def _write_takeovers(cfg: TakeoverConfig, index: int) -> list[dict[str, Any]]:
    entries = []
    for episode, extra, lead in takeover_episodes(cfg, _WORKER_DRIVER[0], index):
        part = extra["takeover"].get("part")
        entries += write_recording(cfg, index, episode, extra, lead, part)
    return entries


def record_takeovers(cfg: TakeoverConfig) -> dict[str, Any]:
    """Write the takeover corpus and its manifest (last, so a cut-short run never looks complete); with
    several workers each loads its own driver."""
    driver = _driver(cfg)  # refused before the output folder is touched; it drives here with one worker
    _WORKER_DRIVER[:] = [driver]
    prepare_output(cfg)
    begin = time.perf_counter()
    desc = f"takeovers ({driver.name})"
    entries = write_episodes(cfg, _write_takeovers, desc, initializer=_start_worker, initargs=(cfg,))
    settings = {name: getattr(cfg, name) for name in ("driver", *TAKEOVER_RANGES)}
    manifest = write_manifest(cfg, entries, time.perf_counter() - begin, {"takeover": settings})
    ended = {entry["episode_index"] for entry in entries if entry["takeover"]["drive_ended"]}
    logger.info(
        "%d recordings; %d of %d drives ended (contact or goal) before their (last) takeover time",
        len(entries),
        len(ended),
        cfg.episodes,
    )
    return manifest


@command("autotraces-takeover", bad_input=(WorldError,))
def main(cfg: TakeoverConfig) -> None:
    record_takeovers(cfg)


if __name__ == "__main__":
    main()
