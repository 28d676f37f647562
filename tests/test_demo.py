"""The one-command demo, quick mode: every stage of the product runs and the report is written."""

import json

from lerobot_autotraces.demo import DemoConfig, run


def test_quick_demo_writes_a_report_with_every_method_and_test_set(tmp_path):
    report = run(DemoConfig(output_dir=tmp_path, quick=True, workers=1))
    text = report.read_text()
    for section in ("## held_out_split", "## held_out_scene", "## What the numbers show"):
        assert section in text
    for method in ("autotraces-point", "llava-video-text", "act", "constant_velocity"):
        assert f"| {method} |" in text
    for test in ("held_out_split", "held_out_scene"):
        assert (tmp_path / "benchmark" / test / "cases.png").stat().st_size > 10_000
    results = json.loads((tmp_path / "report.json").read_text())["results"]
    assert results["held_out_scene"][0]["horizons"]["10"]["n"] > 0
    # A rerun resumes: every stage is found finished and the same numbers come back.
    again = run(DemoConfig(output_dir=tmp_path, quick=True, workers=1))
    assert json.loads((again.parent / "report.json").read_text())["results"] == results
