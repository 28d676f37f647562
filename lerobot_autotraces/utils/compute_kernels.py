"""What decides a CPU run's rounding: the instructions PyTorch's kernels, MKL and oneDNN use, and the
thread count. The same command with other values gives other numbers (README, "The demo"), so every
suite names them beside its results."""

import logging
import os
import platform
import sys

import torch

# What every x86-64 machine with AVX2 computes alike: PyTorch's, MKL's and oneDNN's AVX2 kernels on two
# threads (README, "The demo": this pinning gave one machine with AVX-512 the numbers of one without it).
PORTABLE_KERNELS = {
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "OMP_NUM_THREADS": "2",
}
X86_64 = ("x86_64", "AMD64")
# The environment variables that choose those instructions and threads: these and two more of MKL's.
KERNEL_VARIABLES = (*PORTABLE_KERNELS, "MKL_CBWR", "MKL_NUM_THREADS")

logger = logging.getLogger(__name__)


def portable_environment(environ: dict[str, str], machine: str) -> dict[str, str] | None:
    """`environ` with PORTABLE_KERNELS set, or None where nothing is to change: already set, or not an
    x86-64 machine (its kernels are others and cannot be pinned to these)."""
    if machine not in X86_64 or all(environ.get(k) == v for k, v in PORTABLE_KERNELS.items()):
        return None
    return {**environ, **PORTABLE_KERNELS}


def restart_with_portable_kernels() -> None:
    """Start this command again in its own process with PORTABLE_KERNELS in its environment.

    The kernels are chosen when PyTorch, MKL and oneDNN first compute, so they are set before the process
    starts, not from within it; the training and evaluation processes it starts inherit them.
    """
    environment = portable_environment(dict(os.environ), platform.machine())
    if environment is not None:
        logger.info("Starting again with %s", " ".join(f"{k}={v}" for k, v in PORTABLE_KERNELS.items()))
        sys.stdout.flush()
        sys.stderr.flush()
        os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]], environment)


def compute_kernels() -> dict:
    """This process's PyTorch version, CPU kernel set, thread count and the kernel variables set."""
    return {
        "torch": torch.__version__,
        "machine": platform.machine(),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": torch.get_num_threads(),
        "environment": {name: os.environ[name] for name in KERNEL_VARIABLES if name in os.environ},
    }


def describe_kernels(kernels: dict) -> str:
    """One sentence for a report: which kernels and threads produced its numbers."""
    where = ", ".join([kernels["machine"], *(f"{k}={v}" for k, v in kernels["environment"].items())])
    threads = f"{kernels['threads']} thread{'' if kernels['threads'] == 1 else 's'}"
    return (
        f"Computed with PyTorch {kernels['torch']}'s {kernels['cpu_capability']} CPU kernels on {threads} "
        f"({where}): other kernels or thread counts round differently, and the numbers move as with another "
        "training seed."
    )
