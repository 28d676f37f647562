import json
import subprocess
import sys

from lerobot_autotraces.utils.compute_kernels import describe_kernels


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
