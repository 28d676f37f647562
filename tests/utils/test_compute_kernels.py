import json
import subprocess
import sys

from lerobot_autotraces.utils import compute_kernels
from lerobot_autotraces.utils.compute_kernels import (
    PORTABLE_KERNELS,
    describe_kernels,
    portable_environment,
    restart_with_portable_kernels,
)


def test_the_kernels_a_run_used_are_read_from_torch_and_its_environment():
    # A process whose PyTorch kernels and threads are pinned, as a user pins them to compare two machines.
    code = (
        "import json; from lerobot_autotraces.utils.compute_kernels import compute_kernels; "
        "print(json.dumps(compute_kernels()))"
    )
    env = {"ATEN_CPU_CAPABILITY": "default", "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    pinned = json.loads(out.stdout)
    assert pinned["cpu_capability"] == "DEFAULT" and pinned["threads"] == 1
    assert pinned["environment"] == {"ATEN_CPU_CAPABILITY": "default", "OMP_NUM_THREADS": "1"}
    line = describe_kernels(pinned)
    assert "DEFAULT CPU kernels on 1 thread (" in line and "ATEN_CPU_CAPABILITY=default" in line


def test_the_demo_restarts_itself_once_with_the_portable_kernels(monkeypatch):
    started = []
    monkeypatch.setattr(compute_kernels.os, "execve", lambda *call: started.append(call))
    monkeypatch.setattr(compute_kernels.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(
        compute_kernels.sys, "orig_argv", ["python", "/venv/bin/autotraces-demo", "--quick=true"]
    )
    for name in PORTABLE_KERNELS:
        monkeypatch.delenv(name, raising=False)
    # The user's own thread count is replaced, the other variables kept.
    monkeypatch.setenv("OMP_NUM_THREADS", "8")
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    restart_with_portable_kernels()
    ((executable, argv, environment),) = started
    assert argv == [executable, "/venv/bin/autotraces-demo", "--quick=true"]
    assert environment["ATEN_CPU_CAPABILITY"] == "avx2" and environment["OMP_NUM_THREADS"] == "2"
    assert environment["MKL_ENABLE_INSTRUCTIONS"] == environment["ONEDNN_MAX_CPU_ISA"] == "AVX2"
    assert environment["HF_HUB_OFFLINE"] == "1"
    # The restarted process has them already, so it runs on instead of restarting again.
    assert portable_environment(environment, "x86_64") is None
    # Another architecture's kernels are not these: nothing to pin there.
    assert portable_environment({}, "arm64") is None
