"""The embedded default's vision tower: what it is pretrained against, determinism, the cache, freezing."""

import math

import numpy as np
import pytest
import torch

from lerobot_autotraces.backbones import load_backbone
from lerobot_autotraces.backbones import smollm2 as smollm2_module
from lerobot_autotraces.backbones.world_vision import (
    COLUMNS,
    MAX_RANGE_M,
    PRETRAINING_FAMILIES,
    VisionPretrainingConfig,
    free_space,
    render_corpus,
)
from lerobot_autotraces.world.scenes import Scene
from lerobot_autotraces.world.shapes import box

SMALL = VisionPretrainingConfig(scenes_per_family=1, poses_per_scene=4, epochs=1, batch_size=8)


def _scene(obstacles) -> Scene:
    return Scene(
        family="corridor",
        seed=0,
        bounds=(-20.0, -20.0, 20.0, 20.0),
        obstacles=tuple(obstacles),
        pedestrians=(),
        robot_start=(0.0, 0.0, 0.0),
        robot_goals=((8.0, 0.0),),
        floor_colours=((90, 90, 90), (120, 120, 120)),
        tile_m=1.0,
        sky=(200, 200, 220),
    )


def test_free_space_is_the_distance_to_the_first_obstacle_or_person_along_each_ray():
    scene = _scene([box("crate", (5.0, 0.0), (0.5, 3.0), 1.0, (100, 80, 60))])
    angles = np.array([0.0, math.radians(80)])
    pose = np.array([0.0, 0.0, 0.0])
    distance, person = free_space(scene, pose, angles, np.zeros((0, 2)), np.zeros(0))
    assert distance[0] == pytest.approx(4.5, abs=0.05)  # the crate's near face
    assert distance[1] == MAX_RANGE_M and not person.any()  # nothing to the left within range
    distance, person = free_space(scene, pose, angles, np.array([[3.0, 0.0]]), np.array([0.3]))
    assert distance[0] == pytest.approx(2.7, abs=1e-6) and person.tolist() == [True, False]
    turned = free_space(scene, np.array([0.0, 0.0, math.pi]), angles[:1], np.zeros((0, 2)), np.zeros(0))
    assert turned[0][0] == MAX_RANGE_M  # facing away, the crate is out of sight


@pytest.mark.slow
def test_the_corpus_is_deterministic_and_only_from_training_families():
    frames, targets = render_corpus(SMALL, crop_width=120)
    again, targets_again = render_corpus(SMALL, crop_width=120)
    assert "office" not in PRETRAINING_FAMILIES
    assert frames.shape == (SMALL.scenes_per_family * len(PRETRAINING_FAMILIES) * 4, 120, 160, 3)
    assert targets.shape == (len(frames), COLUMNS, 2)
    assert np.array_equal(frames, again) and np.array_equal(targets, targets_again)
    assert frames.std() > 10  # rendered scenes, not blank frames
    assert (targets[..., 0] < math.log(MAX_RANGE_M)).any()  # some rays hit something


@pytest.mark.slow
def test_pretraining_is_cached_and_reproducible(tmp_path, monkeypatch):
    """First load pretrains into the cache; a later one loads it, the same weights, without training."""
    first = load_backbone("tiny")
    before = first.model.model.vision_tower.state_dict()
    before = {k: v.clone() for k, v in before.items()}
    smollm2_module.ensure_world_vision(first, SMALL, tmp_path / "vision")
    changed = first.model.model.vision_tower.state_dict()
    assert any(not torch.equal(before[k], changed[k]) for k in before)
    assert (tmp_path / "vision" / smollm2_module.VISION_REPORT).is_file()
    assert all(not p.requires_grad for p in first.vision_parameters)

    def no_training(*args, **kwargs):
        raise AssertionError("the cache should have served")

    monkeypatch.setattr(smollm2_module, "pretrain_vision", no_training)
    second = load_backbone("tiny")
    smollm2_module.ensure_world_vision(second, SMALL, tmp_path / "vision")
    for name in ("vision_tower", "multi_modal_projector"):
        a = getattr(first.model.model, name).state_dict()
        b = getattr(second.model.model, name).state_dict()
        assert all(torch.equal(a[k], b[k]) for k in a)
    monkeypatch.undo()
    third = load_backbone("tiny")  # the same seed pretrains to the same weights
    smollm2_module.ensure_world_vision(third, SMALL, tmp_path / "again")
    a, b = first.model.model.vision_tower.state_dict(), third.model.model.vision_tower.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
