"""The closed-loop environment: seeded episodes, the contract's observations (the converter's frames), the
robot's motion, the state's goal, how episodes end, and the lerobot-eval config and vector envs."""

import json
import math
import subprocess
import sys
import tracemalloc
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from lerobot.configs import FeatureType, PolicyFeature
from lerobot.datasets import LeRobotDataset
from lerobot.envs import make_env, preprocess_observation
from lerobot.envs.configs import EnvConfig
from lerobot.envs.utils import env_to_policy_features

from conversion.convert import ConvertConfig, convert
from lerobot_autotraces.dataset_contract import to_frame
from lerobot_autotraces.envs import SocialNavEnv, check_policy_features
from lerobot_autotraces.envs.motion import arc_command
from lerobot_autotraces.envs.observation import ContractCamera
from lerobot_autotraces.world import WorldConfig, episode_scene, generate, simulate
from lerobot_autotraces.world.planner import RobotLimits
from lerobot_autotraces.world.scenes import PedestrianSpec, Scene
from lerobot_autotraces.world.shapes import box
from tests.fixtures import episodes

GREY = (170, 170, 165)


def _corridor(length: float = 14.0, obstacles=(), pedestrians=()) -> Scene:
    """An empty 3 m corridor along +x, the robot at one end facing the goal at the other."""
    half = 1.5
    walls = [box("wall", (length / 2, s * (half + 0.1)), (length / 2 + 0.2, 0.1), 2.6, GREY) for s in (-1, 1)]
    return Scene(
        family="corridor",
        seed=0,
        bounds=(0.0, -half, length, half),
        obstacles=tuple(walls) + tuple(obstacles),
        pedestrians=tuple(pedestrians),
        robot_start=(1.5, 0.0, 0.0),
        robot_goals=((length - 1.5, 0.0),),
        floor_colours=((175, 170, 160), (150, 146, 138)),
        tile_m=0.6,
        sky=(235, 235, 228),
    )


def _towards_goal(observation, step_m: float = 1.0) -> np.ndarray:
    """Straight at the state's goal, at most `step_m` per step."""
    goal = observation["agent_pos"][-2:].astype(np.float64)
    return np.array([*(goal * min(1.0, step_m / max(np.linalg.norm(goal), 1e-9))), 0.0], np.float32)


def _run(env, scene=None, seed=0, policy=_towards_goal, steps=200):
    observation, info = env.reset(seed=seed, options=None if scene is None else {"scene": scene})
    for _ in range(steps):
        observation, reward, terminated, truncated, info = env.step(policy(observation))
        if terminated or truncated:
            break
    return observation, reward, terminated, truncated, info


@pytest.mark.slow
def test_a_seed_fixes_the_episode():
    runs = []
    for seed in (7, 7, 8):
        env = SocialNavEnv("plaza")
        observation, _ = env.reset(seed=seed)
        frames, states = [observation["pixels"]["front"]], [observation["agent_pos"]]
        for _ in range(3):
            observation, *_ = env.step(np.array([0.6, 0.05, 0.1], np.float32))
            frames.append(observation["pixels"]["front"])
            states.append(observation["agent_pos"])
        runs.append((np.stack(frames), np.stack(states), env.episode_log().people))
    for a, b in zip(runs[0], runs[1], strict=True):
        assert np.array_equal(a, b)
    assert not np.array_equal(runs[0][0], runs[2][0])


def test_observations_are_the_contract():
    env = SocialNavEnv("office", history_length=8)
    observation, info = env.reset(seed=1)
    assert env.observation_space.contains(observation)
    frame = observation["pixels"]["front"]
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8
    state = observation["agent_pos"]
    assert state.shape == (18,) and state.dtype == np.float32
    assert np.array_equal(state[:16], np.zeros(16))  # history before the start clamps to the start pose
    assert info["is_success"] is False and info["social_metrics"]["time_s"] == 0.0
    for k in range(1, 4):
        observation, *_ = env.step(np.array([0.8, 0.0, 0.0], np.float32))
        log = env.episode_log()
        pose = log.robot[-1]
        history = observation["agent_pos"][:16].reshape(8, 2)
        starts = log.robot[np.maximum(np.arange(k - 8, k), 0) * env._substeps, :2]  # one pose per second
        cos, sin = math.cos(pose[2]), math.sin(pose[2])
        d = starts - pose[:2]
        expected = np.stack([cos * d[:, 0] + sin * d[:, 1], -sin * d[:, 0] + cos * d[:, 1]], 1)
        np.testing.assert_allclose(history, expected, atol=1e-5)
    assert env.render().shape == (240, 640, 3)


@pytest.mark.slow
def test_frames_are_the_converters_frames(tmp_path):
    """Env frame at reset and camera frames along a world episode == the converted dataset's frames (up to the
    raw bag's JPEG), and the env's start matches the recording's first state."""
    world = WorldConfig(
        output_dir=tmp_path / "raw", format="scand", episodes=1, families="office", max_duration_s=12.0
    )
    generate(world)
    data_root = tmp_path / "data"
    convert(ConvertConfig(source="scand", raw_dir=tmp_path / "raw", output_dir=data_root, use_videos=False))
    dataset = LeRobotDataset("local/world", root=data_root / "train")
    scene = episode_scene(world.family_list, world.seed, 0)
    env = SocialNavEnv("office", raw_format="scand", robot="spot")
    observation, _ = env.reset(options={"scene": scene})

    def dataset_frame(k: int) -> np.ndarray:
        return (dataset[k]["observation.images.front"].permute(1, 2, 0).numpy() * 255).round()

    assert np.abs(observation["pixels"]["front"] - dataset_frame(0)).mean() < 2.0
    data = episodes(data_root / "train")[0]
    np.testing.assert_allclose(observation["agent_pos"][:-2], data["observation.state"][0, :-2], atol=1e-6)

    run = simulate(scene, world.simulation())
    camera = ContractCamera(scene, "scand", "spot", (160, 120))
    for k in (3, 8):
        step = 20 * k  # 1 Hz frames of a 20 Hz run
        np.testing.assert_allclose(data["pose"][k], run.robot[step], atol=1e-4)
        frame = camera(run.robot[step], run.pedestrians[step], run.headings[step]).astype(np.float64)
        assert np.abs(frame - dataset_frame(k)).mean() < 2.0


def test_arc_commands_keep_their_curvature_within_the_limits():
    limits = RobotLimits(max_speed=1.2, max_turn_rate=1.0)
    assert arc_command(np.array([1.0, 0.0, 0.0]), 1.0, limits) == pytest.approx((1.0, 0.0))
    speed, turn = arc_command(np.array([1.0, 1.0, 0.0]), 1.0, limits)  # a quarter circle of radius 1
    assert turn == pytest.approx(1.0) and speed / turn == pytest.approx(1.0)
    assert arc_command(np.array([0.0, 0.5, 0.0]), 1.0, limits) == pytest.approx((0.0, 1.0))  # no sideways
    assert arc_command(np.array([0.0, 0.0, -0.4]), 1.0, limits) == pytest.approx((0.0, -0.4))


def test_the_robot_drives_commanded_motions():
    env = SocialNavEnv("corridor")
    env.reset(options={"scene": _corridor(length=30.0)})
    for _ in range(2):
        env.step(np.array([0.5, 0.0, 0.0], np.float32))
    poses = env.episode_log().robot[:: env._substeps]
    assert poses[1, 0] - poses[0, 0] == pytest.approx(0.3875)  # +0.05 m/s every 0.05 s step up to 0.5 m/s
    assert poses[2, 0] - poses[1, 0] == pytest.approx(0.5)  # then the command exactly
    before = env.episode_log().robot[-1]
    env.step(np.array([0.0, 0.5, 0.0], np.float32))
    after = env.episode_log().robot[-1]
    assert after[2] > before[2] + 0.5 and np.linalg.norm(after[:2] - before[:2]) < 0.15  # braking, turning
    with pytest.raises(ValueError, match="3 finite numbers"):
        env.step(np.array([np.nan, 0.0, 0.0]))


def test_the_states_goal_follows_the_route():
    env = SocialNavEnv("corridor", goal_horizon_s=30.0, route_speed_mps=1.1)
    observation, _ = env.reset(options={"scene": _corridor(length=60.0)})
    assert observation["agent_pos"][-2:] == pytest.approx([33.0, 0.0], abs=0.3)  # 33 m along the route
    observation, _ = env.reset(options={"scene": _corridor(length=14.0)})
    assert observation["agent_pos"][-2:] == pytest.approx([11.0, 0.0], abs=1e-6)  # the final goal, nearer
    observation, _ = env.reset(seed=2)
    goal = observation["agent_pos"][-2:]
    assert 0 < np.linalg.norm(goal) <= 33.0 + 1e-3


@pytest.mark.slow
def test_the_expert_future_labels_a_visited_state_and_leaves_the_episode_alone():
    env, twin = SocialNavEnv("plaza"), SocialNavEnv("plaza")
    env.reset(seed=3), twin.reset(seed=3)
    for _ in range(2):  # drive off the expert's states: the label is the planner's way back from here
        env.step(np.array([0.8, 0.3, 0.3])), twin.step(np.array([0.8, 0.3, 0.3]))
    future = env.expert_future(4)
    assert future.shape == (4, 2) and future.dtype == np.float32
    start = env.world_truth().pose
    for k in range(4):  # the label is where the expert really drives the robot, people reacting
        observation, *_ = env.step(env.expert_action())
        assert to_frame(env.world_truth().pose[:2], start) == pytest.approx(future[k], abs=1e-5)
    for _ in range(4):  # and labelling changed nothing of the episode itself
        seen, *_ = twin.step(twin.expert_action())
    np.testing.assert_array_equal(seen["agent_pos"], observation["agent_pos"])
    np.testing.assert_array_equal(seen["pixels"]["front"], observation["pixels"]["front"])
    short = SocialNavEnv("corridor")
    short.reset(options={"scene": _corridor(length=4.0)})
    assert short.expert_future(20) is None  # the goal comes first: no label of that length exists


def test_an_episode_ends_at_the_goal():
    _, reward, terminated, truncated, info = _run(SocialNavEnv("corridor"), _corridor())
    m = info["social_metrics"]
    assert terminated and not truncated and info["is_success"] and reward == 1.0
    assert m["success"] and not m["collision"] and m["path_length_ratio"] == pytest.approx(1.0, abs=0.05)
    assert 10 < m["time_to_goal_s"] < 14 and m["min_person_distance_m"] != m["min_person_distance_m"]  # NaN
    log = info["episode_log"]
    assert np.linalg.norm(log.robot[-1, :2] - log.goals[-1]) < 0.5 and log.reached_goal


def test_an_episode_ends_in_a_collision_or_at_the_time_limit():
    crate = box("crate", (6.0, 0.0), (0.4, 1.6), 1.0, (200, 40, 40))
    _, reward, terminated, _, info = _run(SocialNavEnv("corridor"), _corridor(obstacles=[crate]))
    assert terminated and not info["is_success"] and reward == 0.0
    assert info["social_metrics"]["collision_obstacle"] and not info["social_metrics"]["collision_person"]

    slow = PedestrianSpec(
        start=(6.0, 0.0),
        goal=(6.0, 0.0),
        position=(6.0, 0.0),
        speed=0.2,
        radius=0.25,
        height=1.7,
        shirt=GREY,
        trousers=GREY,
        skin=GREY,
    )
    _, _, terminated, _, info = _run(SocialNavEnv("corridor"), _corridor(pedestrians=[slow]))
    assert terminated and info["social_metrics"]["collision_person"] and not info["is_success"]

    env = SocialNavEnv("corridor", episode_time_s=3.0)
    stand = lambda observation: np.zeros(3, np.float32)  # noqa: E731
    _, _, terminated, truncated, info = _run(env, _corridor(), policy=stand)
    assert truncated and not terminated and info["social_metrics"]["timeout"] and not info["is_success"]
    assert len(info["episode_log"].subgoals) == 4  # reset + 3 steps


def test_lerobot_eval_config_and_vector_envs():
    config = EnvConfig.get_choice_class("autotraces_social_nav")(task="street", episode_time_s=2.0)
    features = env_to_policy_features(config)
    assert {key: ft.shape for key, ft in features.items()} == {
        "action": (3,),
        "observation.state": (18,),
        "observation.images.front": (3, 120, 160),
    }
    envs = make_env(config, n_envs=2)
    vector = envs["autotraces_social_nav"][0]
    observation, _ = vector.reset(seed=[3, 4])
    batch = preprocess_observation(observation)
    assert batch["observation.images.front"].shape == (2, 3, 120, 160)
    assert batch["observation.state"].shape == (2, 18)
    assert vector.call("_max_episode_steps") == (2, 2) and vector.call("task_description")[0]
    for _ in range(2):
        _, _, terminated, truncated, info = vector.step(np.zeros((2, 3), np.float32))
    assert (terminated | truncated).all() and info["is_success"].shape == (2,)
    assert info["social_metrics"]["min_person_distance_m"].shape == (2,)
    vector.close()
    assert isinstance(gym.make(config.gym_id, family="corridor").unwrapped, SocialNavEnv)
    with pytest.raises(ValueError, match="not one of"):
        EnvConfig.get_choice_class("autotraces_social_nav")(task="moon")


@pytest.mark.slow
def test_a_vector_env_reports_success_and_holds_finished_episodes():
    """lerobot-eval reads `is_success` from the step's info; a finished sub-env is not reset behind its back
    (its episode log stays readable) until a new rollout's reset."""
    config = EnvConfig.get_choice_class("autotraces_social_nav")(task="corridor")
    vector = config.create_envs(n_envs=2)["autotraces_social_nav"][0]
    observation, _ = vector.reset(options={"scene": _corridor()})
    for _ in range(20):
        goals = observation["agent_pos"][:, -2:]
        actions = np.zeros((2, 3), np.float32)
        actions[:, :2] = goals / np.maximum(np.linalg.norm(goals, axis=1, keepdims=True), 1.0)
        observation, _, terminated, _, info = vector.step(actions)
        if terminated.all():
            break
    assert terminated.all() and info["is_success"].tolist() == [True, True]
    again = vector.step(np.zeros((2, 3), np.float32))  # gymnasium's autoreset step: the episode held
    assert np.array_equal(again[0]["agent_pos"], observation["agent_pos"])
    assert vector.call("episode_log")[0].reached_goal
    observation, _ = vector.reset(seed=[5, 6])
    assert not np.array_equal(observation["agent_pos"], again[0]["agent_pos"])
    vector.close()


def test_policy_inputs_must_match_the_environment():
    config = EnvConfig.get_choice_class("autotraces_social_nav")()
    env_features = env_to_policy_features(config)
    matching = {k: v for k, v in env_features.items() if v.type is not FeatureType.ACTION}
    check_policy_features(matching, env_features)
    wrong = {
        "observation.state": PolicyFeature(type=FeatureType.STATE, shape=(20,)),
        "observation.images.left": PolicyFeature(type=FeatureType.VISUAL, shape=(3, 120, 160)),
    }
    with pytest.raises(ValueError, match=r"observation\.state: the policy expects \(20,\).*images\.left"):
        check_policy_features(wrong, env_features)
    renamed = {"observation.images.left": matching["observation.images.front"]}
    check_policy_features(renamed, env_features, {"observation.images.front": "observation.images.left"})


@pytest.mark.slow
def test_the_speed_benchmark_runs(tmp_path):
    out = tmp_path / "env_speed.json"
    script = Path(__file__).resolve().parents[2] / "benchmarks" / "env_speed.py"
    args = [sys.executable, str(script), "--families=corridor", "--steps=3", f"--output={out}"]
    result = subprocess.run(args, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    speed = json.loads(out.read_text())
    assert speed["steps_per_s"] > 0 and speed["families"]["corridor"]["steps"] == 3


def _reset_memory(episode_time_s: float) -> tuple[SocialNavEnv, int]:
    """The environment and the bytes a reset of it leaves allocated (traced by tracemalloc)."""
    env = SocialNavEnv("plaza", episode_time_s=episode_time_s)
    tracemalloc.start()
    try:
        env.reset(seed=3)
        allocated, _ = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return env, allocated


@pytest.mark.slow
def test_episode_buffers_grow_with_the_episode_not_with_its_time_limit():
    """An hour's limit (72 001 world steps) costs a reset what two minutes cost: the log grows by chunks."""
    short, short_bytes = _reset_memory(120.0)
    hour, hour_bytes = _reset_memory(3600.0)
    logs = (hour._robot, hour._people, hour._clearance)
    assert sum(log.allocated_bytes for log in logs) < 200_000  # was 72 001 rows of every buffer (12.7 MB)
    assert hour_bytes - short_bytes < 1_000_000
    # The log grows past its first chunk and holds every world step.
    env = SocialNavEnv("corridor", episode_time_s=3600.0)
    env.reset(options={"scene": _corridor()})
    for _ in range(60):  # 60 steps of 20 world steps: past the first chunk of 1024 rows
        env.step(np.zeros(3, np.float32))
    log = env.episode_log()
    assert log.robot.shape == (60 * 20 + 1, 3) and log.obstacle_clearance.shape == (60 * 20 + 1,)
    assert env._robot.allocated_bytes == 2048 * 3 * 8
    np.testing.assert_array_equal(log.robot[-1], env._pose)


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [
        ("episode_time_s", 1e9, r"episode_time_s must be a number in \(0, 3600\], got 1000000000\.0"),
        ("episode_time_s", 1e6, r"episode_time_s must be a number in \(0, 3600\]"),
        ("episode_time_s", 0.0, r"episode_time_s must be a number in \(0, 3600\], got 0\.0"),
        ("episode_time_s", -5.0, r"episode_time_s must be a number in \(0, 3600\]"),
        ("episode_time_s", float("nan"), r"episode_time_s must be a number in \(0, 3600\], got nan"),
        ("episode_time_s", float("inf"), r"episode_time_s must be a number in \(0, 3600\], got inf"),
        ("image_width", 100_000, r"image_width must be a whole number in \[8, 4096\], got 100000"),
        ("image_height", 0, r"image_height must be a whole number in \[8, 4096\], got 0"),
        ("history_length", 10_000, r"history_length must be a whole number in \[1, 64\]"),
        ("fps", 0, r"fps must be a whole number in \[1, 20\], got 0"),
        ("route_speed_mps", 0.0, r"route_speed_mps must be a number in \(0, 10\]"),
    ],
)
def test_sizing_settings_out_of_range_are_refused_naming_the_field(field, value, says):
    with pytest.raises(ValueError, match="--env." + says):
        EnvConfig.get_choice_class("autotraces_social_nav")(**{field: value})
    kwargs = {"image_size": (160, 120)}
    if field in ("image_width", "image_height"):
        kwargs["image_size"] = (value, 120) if field == "image_width" else (160, value)
    else:
        kwargs[field] = value
    with pytest.raises(ValueError, match=f"^{says}"):
        SocialNavEnv("office", **kwargs)


@pytest.mark.parametrize("n_envs", [0, 10_000])
def test_a_batch_of_environments_out_of_range_is_refused(n_envs):
    config = EnvConfig.get_choice_class("autotraces_social_nav")()
    with pytest.raises(
        ValueError, match=rf"--eval\.batch_size must be a whole number in \[1, 256\], got {n_envs}"
    ):
        config.create_envs(n_envs)
