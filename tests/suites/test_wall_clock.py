import json

import pytest

from lerobot_autotraces.suites.wall_clock import WALL_CLOCK_LOG, WallClock


def test_phases_are_summed_over_attempts_and_a_failed_one_is_marked(tmp_path):
    clock = WallClock(tmp_path)
    with clock.phase("train act"):
        pass
    with pytest.raises(RuntimeError), clock.phase("evaluate act"):
        raise RuntimeError("killed")
    with clock.phase("train act"):  # a rerun that reuses the finished run
        pass
    summary = clock.write_report("quick")
    assert list(summary["phases"]) == ["train act", "evaluate act"]
    assert summary["phases"]["train act"]["attempts"] == 2 and summary["phases"]["train act"]["finished"]
    assert not summary["phases"]["evaluate act"]["finished"]
    report = (tmp_path / "wall_clock.md").read_text()
    assert "| evaluate act | 0 min 00 s (not finished) | 1 |" in report and "**total**" in report


def test_a_line_cut_short_by_a_kill_is_dropped_and_other_damage_is_refused(tmp_path):
    log = tmp_path / WALL_CLOCK_LOG
    log.write_text(json.dumps({"phase": "data", "seconds": 61.0, "finished": True}) + '\n{"phase": "tr')
    assert WallClock(tmp_path).summary() == {
        "phases": {"data": {"seconds": 61.0, "attempts": 1, "finished": True}},
        "total_s": 61.0,
    }
    log.write_text(json.dumps({"phase": "data", "seconds": "a minute", "finished": True}) + "\n")
    with pytest.raises(ValueError, match=r"line 1 is no phase record: 'seconds' is 'a minute'"):
        WallClock(tmp_path).summary()


def test_a_linked_log_is_refused_before_anything_is_written(tmp_path):
    elsewhere = tmp_path / "elsewhere.jsonl"
    elsewhere.write_text("")
    out = tmp_path / "suite"
    out.mkdir()
    (out / WALL_CLOCK_LOG).symlink_to(elsewhere)
    with pytest.raises(ValueError, match="is a symbolic link"):
        WallClock(out)
    assert elsewhere.read_text() == ""
