import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

import pytest  # noqa: E402
import torch  # noqa: E402

from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import write_sample_dataset  # noqa: E402


@pytest.fixture(scope="session")
def sample_dataset_root(tmp_path_factory) -> str:
    """A small dataset in the contract, written once per test session."""
    root = tmp_path_factory.mktemp("data") / "sample"
    write_sample_dataset(SampleDataConfig(output_dir=root, episodes=3, frames=24, use_videos=False))
    return str(root)


@pytest.fixture(autouse=True)
def _few_threads():
    torch.set_num_threads(2)
    torch.manual_seed(0)
