"""`autotraces-sample-data` writes the contract as the converters do: a 30 s goal, no invented motion."""

import numpy as np

from lerobot_autotraces.dataset_contract import read_navigation_metadata
from lerobot_autotraces.world.configuration_world import SampleDataConfig
from lerobot_autotraces.world.sample_data import arc_path, write_sample_dataset
from tests.fixtures import assert_actions_reach_next_poses, episodes


def test_sample_data_actions_are_real_motions_to_a_final_pose(tmp_path):
    cfg = SampleDataConfig(output_dir=tmp_path / "sample", episodes=3, frames=12, seed=4, use_videos=False)
    dataset = write_sample_dataset(cfg)
    assert (dataset.num_episodes, dataset.num_frames) == (3, 3 * 12)  # --frames counts frames written
    navigation = read_navigation_metadata(cfg.output_dir)
    assert navigation["goal_horizon_s"] == 30.0 and navigation["goal_horizon_steps"] == 30
    assert "final pose is no frame" in navigation["episode_end"]

    # The generator's own poses, drawn again: frames+1 per episode, the last of which is no frame.
    rng = np.random.default_rng(cfg.seed)
    truth = [arc_path(rng, cfg.frames + 1, 1.0 / cfg.fps) for _ in range(cfg.episodes)]
    for episode, data in episodes(cfg.output_dir).items():
        np.testing.assert_allclose(data["pose"], truth[episode][:-1], atol=1e-5)
    frames = assert_actions_reach_next_poses(cfg.output_dir, lambda episode: truth[episode][-1])
    assert frames == dataset.num_frames
