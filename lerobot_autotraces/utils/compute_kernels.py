"""What decides a CPU run's rounding: the instructions PyTorch's kernels, MKL and oneDNN use, and the
thread count. The same command with other values gives other numbers (README, "The demo"), so every
suite names them beside its results."""

import os
import platform

import torch

# The environment variables that choose those instructions and threads.
KERNEL_VARIABLES = (
    "ATEN_CPU_CAPABILITY",
    "MKL_ENABLE_INSTRUCTIONS",
    "MKL_CBWR",
    "ONEDNN_MAX_CPU_ISA",
    "OMP_NUM_THREADS",
    "MKL_NUM_THREADS",
)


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
