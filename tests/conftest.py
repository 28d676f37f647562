import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
# Under pytest-xdist (`-n 2`, the README's test command) each worker, and every CLI it starts, computes on
# one thread: two workers of two threads each on two cores spin against each other (a training test took
# 5x as long, the whole run longer than without xdist).
THREADS = 1 if "PYTEST_XDIST_WORKER" in os.environ else 2
if THREADS == 1:
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402

from lerobot_autotraces.world.configuration_world import SampleDataConfig  # noqa: E402
from lerobot_autotraces.world.sample_data import write_sample_dataset  # noqa: E402

# The longest test files, started first so that they run beside the others instead of after them.
LONGEST_FIRST = ("tests/test_demo.py", "tests/suites/test_benchmark.py")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    def rank(item: pytest.Item) -> int:
        path = item.nodeid.split("::")[0]
        return LONGEST_FIRST.index(path) if path in LONGEST_FIRST else len(LONGEST_FIRST)

    items.sort(key=rank)  # stable: every file keeps its own order


@pytest.fixture(scope="session")
def sample_dataset_root(tmp_path_factory) -> str:
    """A small dataset in the contract, written once per test session."""
    root = tmp_path_factory.mktemp("data") / "sample"
    write_sample_dataset(SampleDataConfig(output_dir=root, episodes=3, frames=24, use_videos=False))
    return str(root)


@pytest.fixture(autouse=True)
def _few_threads():
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
