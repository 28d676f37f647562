"""A command's first screen is its own: known-harmless third-party warnings are silenced at start-up."""

import subprocess
import sys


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
