"""One convention for every command: draccus `--key=value` options, and bad input refused in one line
(`autotraces-X: ...`, exit status 2) on a first screen that is the command's own."""

import importlib
import tomllib
from pathlib import Path

import pytest

from tests.fixtures import run_cli

SCRIPTS = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["scripts"]


@pytest.mark.parametrize("name", sorted(SCRIPTS))
def test_every_command_parses_its_options_with_draccus(name, capsys):
    module, _, function = SCRIPTS[name].partition(":")
    main = getattr(importlib.import_module(module), function)
    with pytest.raises(SystemExit) as stop:
        main(["--help"])
    assert stop.value.code == 0
    assert "--config_path" in capsys.readouterr().out  # draccus' own option: configs load from files too


@pytest.mark.slow
def test_bad_input_is_one_line_with_exit_status_2_and_nothing_else(tmp_path):
    result = run_cli("autotraces-eval", "--baseline=constant_velocity", f"--output_dir={tmp_path}")
    assert result.returncode == 2
    expected = "autotraces-eval: --dataset.root=TEST_DATASET is required."
    assert result.stderr.strip().splitlines()[-1] == expected
    for noise in ("Traceback", "Support for Transformers", "libtorchcodec"):
        assert noise not in result.stderr


@pytest.mark.slow
def test_video_encoding_banners_stay_off_the_console(tmp_path):
    raw, out = tmp_path / "raw", tmp_path / "out"
    world = run_cli("autotraces-world", f"--output_dir={raw}", "--episodes=1", "--max_duration_s=6")
    assert world.returncode == 0, world.stderr[-2000:]
    splits = ["--test_fraction=0", "--val_fraction=0", "--min_segment_frames=3"]
    convert = run_cli(
        "autotraces-convert", "--source=scand", f"--raw_dir={raw}", f"--output_dir={out}", *splits
    )
    assert convert.returncode == 0, convert.stderr[-2000:]
    assert (out / "train" / "videos").is_dir()  # frames were encoded as video
    assert "Svt[info]" not in convert.stdout + convert.stderr
