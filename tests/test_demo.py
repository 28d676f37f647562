"""The one-command demo, quick mode: every stage of the product runs and the report is written."""

import json

import pytest

from lerobot_autotraces.configuration_demo import DemoConfig
from lerobot_autotraces.demo import closed_loop_findings, run


def _closed_loop_run(successes: list[bool]) -> dict:
    return {
        "metrics": {"success": {"mean": sum(successes) / len(successes), "ci": None, "n": len(successes)}}
    }


def test_the_report_says_whether_point_reached_a_goal_where_it_was_trained():
    summary = {
        "trained_families": ["corridor", "plaza"],
        "held_out_families": ["office"],
        "tasks": {
            "corridor": {
                "autotraces-point": _closed_loop_run([True, False]),
                "expert": _closed_loop_run([1, 1]),
            },
            "plaza": {
                "autotraces-point": _closed_loop_run([False, False]),
                "expert": _closed_loop_run([1, 0]),
            },
            "office": {"autotraces-point": _closed_loop_run([True] * 4), "expert": _closed_loop_run([1] * 4)},
        },
    }
    lines = closed_loop_findings(summary)
    # The held-out family's four goals are not counted for the trained families.
    assert lines[0] == (
        "- Closed loop: `autotraces-point` reached the goal in 1 of 4 episodes of the trained families."
    )
    assert (
        "`corridor` (trained on): episodes ending at the goal: `autotraces-point` 1 of 2, `expert` 2 of 2"
        in lines[1]
    )
    assert "`office` (held out)" in lines[3] and "`autotraces-point` 4 of 4" in lines[3]
    for task in ("corridor", "plaza"):
        summary["tasks"][task]["autotraces-point"] = _closed_loop_run([False, False])
    assert closed_loop_findings(summary)[0].endswith("in 0 of 4 episodes of the trained families (in none).")


@pytest.mark.slow
def test_quick_demo_writes_a_report_with_every_method_and_test_set(tmp_path):
    report = run(DemoConfig(output_dir=tmp_path, quick=True, workers=1, max_samples=6))
    text = report.read_text()
    assert "up to 6 samples" in text  # --max_samples sets how many samples each test set evaluates
    for section in ("## held_out_split", "## held_out_scene", "## What the numbers show"):
        assert section in text
    for method in ("autotraces-point", "llava-video-text", "act", "constant_velocity", "goal_line"):
        assert f"| {method} |" in text
    for test in ("held_out_split", "held_out_scene"):
        assert (tmp_path / test / "cases.png").stat().st_size > 10_000
        assert "| autotraces-point beats act (L2) |" in (tmp_path / test / "claims.md").read_text()
    assert (tmp_path / "data" / "scenes" / "val" / "meta" / "info.json").is_file()
    # Every claim is a paired verdict, never a bare comparison of means.
    assert "beats `constant_velocity` on L2: **" in text and "recordings)" in text
    # It names the CPU kernels and threads that rounded its numbers: a rerun elsewhere needs the same.
    assert "CPU kernels on " in text and "round differently" in text
    saved = json.loads((tmp_path / "report.json").read_text())
    results = saved["results"]
    assert [r["policy"] for r in results["held_out_scene"]][0] == "autotraces-point"
    assert results["held_out_scene"][0]["horizons"]["10"]["n"] > 0
    assert "L2_ci" in results["held_out_split"][0]["horizons"]["5"]
    # Closed loop: point, ACT and the references on the same seeded episodes of each trained family (1 in
    # quick mode) and of the held-out family (2), each paired with the references.
    assert "## Closed loop on the trained families and the held-out one" in text and "| expert |" in text
    assert "- Closed loop: `autotraces-point` reached the goal in " in text
    assert "### `corridor` (trained on)" in text and "### `office` (held out, never trained on)" in text
    closed = saved["closed_loop"]
    assert closed["trained_families"] == ["corridor", "plaza", "street"]
    assert closed["held_out_families"] == ["office"]
    assert list(closed["tasks"]) == ["corridor", "plaza", "street", "office"]
    references = {"expert", "straight_to_goal", "constant_velocity"}
    for task, runs in closed["tasks"].items():
        assert set(runs) == {"autotraces-point", "act", *references}
        assert all(r["seeds"] == ([1000, 1001] if task == "office" else [1000]) for r in runs.values())
        assert set(runs["act"]["paired"]) == references
    assert (tmp_path / "closed_loop" / "office" / "autotraces-point" / "rollouts.png").stat().st_size > 5_000
    # A rerun resumes: every stage is found finished and the same numbers come back.
    again = run(DemoConfig(output_dir=tmp_path, quick=True, workers=1, max_samples=6))
    assert json.loads((again.parent / "report.json").read_text())["results"] == results
