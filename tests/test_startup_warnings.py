"""A command's first screen is its own: known-harmless third-party warnings are silenced at start-up."""

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_importing_the_plugin_silences_peft_s_transformers_version_warning():
    code = "import lerobot_policy_autotraces, peft; print('imported', peft.__version__)"
    result = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert "imported" in result.stdout
    assert "Support for Transformers" not in result.stderr


def test_other_warnings_still_show():
    code = "import lerobot_autotraces, warnings; warnings.warn('a real problem', FutureWarning)"
    result = subprocess.run([sys.executable, "-W", "default", "-c", code], capture_output=True, text=True)
    assert "a real problem" in result.stderr


@pytest.mark.slow
def test_a_torchcodec_that_cannot_load_costs_one_line_not_a_traceback():
    code = (
        "import logging, lerobot_autotraces;"
        "logging.basicConfig(level=logging.INFO);"
        "from lerobot.utils.import_utils import get_safe_default_video_backend as backend;"
        "print(backend(), backend())"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    chosen = result.stdout.split()
    assert chosen[0] == chosen[1] and chosen[0] in ("torchcodec", "pyav")
    assert "Traceback" not in result.stderr
    if chosen[0] == "pyav":  # this machine has no system FFmpeg: one line, said once
        assert result.stderr.count("video is decoded with PyAV") == 1
