"""`autotraces-eval --closed_loop=true`: seeded episodes, metrics with intervals, resumable, paired."""

import json

import pytest

from lerobot_autotraces.eval.closed_loop import EPISODES_FILE, HIGHER_IS_BETTER, evaluate_closed_loop
from lerobot_autotraces.eval.evaluate import EvalConfig
from lerobot_autotraces.eval.metrics import EvalError


def _cfg(tmp_path, name: str, baseline: str, **overrides) -> EvalConfig:
    settings = dict(
        baseline=baseline,
        closed_loop=True,
        task="office",
        episodes=3,
        batch_size=2,
        episode_time_s=6,
        output_dir=str(tmp_path / name),
        bootstrap_resamples=200,
    )
    return EvalConfig(**{**settings, **overrides})


def test_metrics_with_intervals_over_seeded_episodes(tmp_path):
    result = evaluate_closed_loop(_cfg(tmp_path, "straight", "straight_to_goal"))
    assert result["seeds"] == [1000, 1001, 1002]
    assert set(result["metrics"]) == set(HIGHER_IS_BETTER)
    for name in ("success", "collision", "timeout", "path_length_ratio", "personal_space_share"):
        row = result["metrics"][name]
        assert row["n"] == 3 and row["ci"][0] <= row["mean"] <= row["ci"][1], name
    rows = [json.loads(line) for line in (tmp_path / "straight" / EPISODES_FILE).read_text().splitlines()]
    # Every episode ended one way: success, a collision or the time limit.
    for row in rows:
        m = row["metrics"]
        assert int(m["success"]) + int(m["collision"]) + int(m["timeout"]) == 1
    on_disk = json.loads((tmp_path / "straight" / "metrics.json").read_text())
    assert on_disk["metrics"] == result["metrics"]
    assert (tmp_path / "straight" / "rollouts.png").stat().st_size > 0
    assert "| success |" in (tmp_path / "straight" / "metrics.md").read_text()


def test_the_same_seeds_give_the_same_episodes_and_a_rerun_resumes(tmp_path):
    first = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=2))
    again = evaluate_closed_loop(_cfg(tmp_path, "b", "constant_velocity", episodes=2))
    assert first["metrics"] == again["metrics"]
    resumed = evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3))
    lines = (tmp_path / "a" / EPISODES_FILE).read_text().splitlines()
    assert len(lines) == 3 and resumed["episodes"] == 3
    with pytest.raises(EvalError, match="other settings"):
        evaluate_closed_loop(_cfg(tmp_path, "a", "constant_velocity", episodes=3, episode_time_s=7))


def test_paired_comparison_on_the_same_seeds(tmp_path):
    evaluate_closed_loop(_cfg(tmp_path, "still", "constant_velocity"))
    result = evaluate_closed_loop(
        _cfg(tmp_path, "straight", "straight_to_goal", compare_to=str(tmp_path / "still"))
    )
    paired = result["comparison"]["metrics"]
    # From rest, constant velocity never moves: it cannot collide, so driving at the goal collides no less.
    assert paired["collision"]["difference"] >= 0
    assert paired["collision"]["n"] == 3
    assert (
        "constant_velocity" in paired["collision"]["verdict"]
        or "no significant" in paired["collision"]["verdict"]
    )


def test_the_expert_reaches_the_goal():
    from lerobot_autotraces.envs import SocialNavEnv

    env = SocialNavEnv(family="corridor")
    env.reset(seed=1000)
    for _ in range(120):
        _, _, terminated, truncated, info = env.step(env.expert_action())
        if terminated or truncated:
            break
    assert info["is_success"] and not info["social_metrics"]["collision"]


def test_unknown_reference_is_named(tmp_path):
    with pytest.raises(EvalError, match="goal_line"):
        evaluate_closed_loop(_cfg(tmp_path, "x", "goal_line"))


def test_a_resumed_run_draws_the_first_episodes_again(tmp_path, monkeypatch):
    from lerobot_autotraces.eval import closed_loop

    drawn = []
    monkeypatch.setattr(closed_loop, "plot_rollouts", lambda pictures, path: drawn.append(pictures))
    evaluate_closed_loop(_cfg(tmp_path, "a", "straight_to_goal", episodes=2, max_plots=2))
    evaluate_closed_loop(_cfg(tmp_path, "a", "straight_to_goal", episodes=3, max_plots=2))
    first, resumed = drawn
    # The resumed run ran seed 1002 alone, yet draws seeds 1000 and 1001 as the first run did.
    assert [p.title for p in resumed] == [p.title for p in first]
    assert all("seed 100" + str(k) in p.title for k, p in enumerate(resumed))
    assert all(p.robot.shape == q.robot.shape and (abs(p.robot - q.robot) < 1e-4).all()
               for p, q in zip(first, resumed, strict=True))  # fmt: skip
    assert sorted(f.name for f in (tmp_path / "a" / "rollouts").iterdir()) == [
        "seed_1000.npz", "seed_1001.npz", "seed_1002.npz"
    ]  # fmt: skip
