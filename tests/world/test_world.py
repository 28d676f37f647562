"""The synthetic world: seeded scenes, social-force pedestrians, a planner that turns because of what is
ahead, a camera that sees it, and genuine-format files that the real readers and the converter accept."""

import json
from dataclasses import replace

import numpy as np
import pytest

from conversion.convert import ConvertConfig, convert
from conversion.gnm import GnmTrajectory
from conversion.recon import ReconFile
from conversion.scand import MAIN_TOPICS, ScandBag
from lerobot_autotraces.dataset_contract import read_navigation_metadata
from lerobot_autotraces.world import (
    FAMILIES,
    Camera,
    Renderer,
    Scene,
    SimulationSettings,
    WorldConfig,
    episode_scene,
    generate,
    make_scene,
    simulate,
)
from lerobot_autotraces.world.export import MANIFEST, main
from lerobot_autotraces.world.pedestrians import Crowd, SocialForceParams
from lerobot_autotraces.world.scenes import PedestrianSpec
from lerobot_autotraces.world.shapes import Obstacle, ObstacleField, box
from tests.fixtures import assert_actions_reach_next_poses, final_poses, raw_odometry, refusal

GREY, RED = (170, 170, 165), (220, 30, 30)
SHORT = SimulationSettings(max_duration_s=12.0)


def _corridor(obstacles=(), length: float = 16.0, half: float = 1.5) -> Scene:
    """A straight, empty corridor along +x with the robot starting at one end, facing the other."""
    walls = [box("wall", (length / 2, s * (half + 0.1)), (length / 2 + 0.2, 0.1), 2.6, GREY) for s in (-1, 1)]
    walls += [box("wall", (x, 0.0), (0.1, half + 0.2), 2.6, GREY) for x in (-0.1, length + 0.1)]
    return Scene(
        family="corridor",
        seed=0,
        bounds=(0.0, -half, length, half),
        obstacles=tuple(walls) + tuple(obstacles),
        pedestrians=(),
        robot_start=(1.5, 0.0, 0.0),
        robot_goals=((length - 1.5, 0.0),),
        floor_colours=((175, 170, 160), (150, 146, 138)),
        tile_m=0.6,
        sky=(235, 235, 228),
    )


def _crate(side: float) -> Obstacle:
    """A red crate filling 1.7 m of the 3 m corridor from its `side` (+1 left, -1 right) wall, at x = 8 m."""
    return box("crate", (8.0, side * 0.65), (0.4, 0.85), 1.0, RED)


@pytest.fixture(scope="module")
def episodes():
    """One full episode of each family (the planner's and the crowd's behaviour over whole runs)."""
    return [simulate(episode_scene(list(FAMILIES), 11, index)) for index in range(len(FAMILIES))]


@pytest.fixture(scope="module")
def corpora(tmp_path_factory):
    """A two-episode corpus of each format (GNM with twins), 12 s episodes."""
    root = tmp_path_factory.mktemp("world")
    for fmt in ("scand", "recon", "gnm"):
        generate(
            WorldConfig(
                output_dir=root / fmt,
                format=fmt,
                episodes=2,
                families="corridor,street",
                seed=5,
                max_duration_s=SHORT.max_duration_s,
                twins=fmt == "gnm",
            )
        )
    return root


def _simulated(index: int):
    return simulate(episode_scene(["corridor", "street"], 5, index), SHORT)


# ---------------------------------------------------------------- scenes


def test_scene_families_are_seeded_and_can_be_held_out():
    for family in FAMILIES:
        assert make_scene(family, 3) == make_scene(family, 3)
        assert make_scene(family, 3) != make_scene(family, 4)
        scene = make_scene(family, 3)
        field = scene.obstacle_field
        assert field.clearance(np.array([scene.robot_start[:2], *scene.robot_goals])).min() > 0.6
        assert len(scene.pedestrians) >= 1 and {o.kind for o in scene.obstacles} - {"wall", "facade"}
    picked = [episode_scene(["corridor", "plaza"], 0, index).family for index in range(6)]
    assert picked == ["corridor", "plaza"] * 3
    assert episode_scene(["office"], 0, 4) != episode_scene(["office"], 0, 5)
    with pytest.raises(ValueError, match="unknown scene family"):
        make_scene("beach", 0)


def test_obstacle_distances_are_exact():
    field = ObstacleField([box("box", (0.0, 0.0), (1.0, 0.5), 1.0, GREY, angle=np.pi / 2)], (-5, -5, 5, 5))
    distance, direction = field.distances(np.array([[2.0, 0.0], [0.0, 3.0], [0.0, 0.0]]))
    np.testing.assert_allclose(distance[:, 0], [1.5, 2.0, -0.5], atol=1e-12)
    np.testing.assert_allclose(direction[:2, 0], [[1.0, 0.0], [0.0, 1.0]], atol=1e-12)
    assert field.clearance(np.array([[4.5, 0.0]]))[0] == pytest.approx(0.5)  # the bounds count too


# ---------------------------------------------------------------- motion


def test_simulation_is_deterministic():
    scene = episode_scene(list(FAMILIES), 2, 1)
    a, b = simulate(scene, SHORT), simulate(scene, SHORT)
    np.testing.assert_array_equal(a.robot, b.robot)
    np.testing.assert_array_equal(a.pedestrians, b.pedestrians)


@pytest.mark.slow
def test_robot_reaches_its_goals_without_collisions(episodes):
    limits = SimulationSettings().limits
    reached = [episode.reached_goal for episode in episodes]
    assert sum(reached) >= len(episodes) - 1, reached
    for episode in episodes:
        summary = episode.summary()
        assert summary["obstacle_contact_steps"] == 0 and summary["pedestrian_contact_steps"] <= 5, summary
        if episode.reached_goal:
            assert 30 <= episode.duration_s <= 100, summary
        speed, turn = episode.commands.T
        assert speed.max() <= limits.max_speed + 1e-9 and np.abs(turn).max() <= limits.max_turn_rate + 1e-9
        assert np.abs(np.diff(turn)).max() <= limits.turn_accel * 0.1 + 1e-9


def test_pedestrians_keep_their_distance(episodes):
    for episode in episodes:
        people = episode.pedestrians
        gaps = np.linalg.norm(people[:, :, None] - people[:, None], axis=-1) - (
            episode.radii[:, None] + episode.radii[None]
        )
        pairs = gaps[:, *np.triu_indices(people.shape[1], 1)]
        assert (pairs < 0).mean() < 0.01 and pairs.min() > -0.25, (episode.scene.family, pairs.min())


def test_two_people_walking_head_on_pass_each_other():
    specs = [
        PedestrianSpec((0.0, 0.0), (10.0, 0.0), (0.0, 0.0), 1.3, 0.25, 1.7, RED, GREY, GREY),
        PedestrianSpec((10.0, 0.0), (0.0, 0.0), (10.0, 0.0), 1.3, 0.25, 1.7, RED, GREY, GREY),
    ]
    crowd = Crowd(specs, SocialForceParams(fluctuation=0.0), seed=0)
    far_away, nowhere = np.array([100.0, 100.0]), ObstacleField([], (-50, -50, 50, 50))
    track = []
    for _ in range(120):
        crowd.step(0.05, nowhere, far_away, np.zeros(2), 0.4)
        track.append(crowd.positions.copy())
    track = np.array(track)
    assert np.linalg.norm(track[:, 0] - track[:, 1], axis=1).min() > 0.5  # never touch
    assert np.abs(track[..., 1]).max() > 0.1  # by stepping aside
    assert track[-1, 0, 0] > 6.0 and track[-1, 1, 0] < 4.0  # and both go on


def test_robot_turns_away_from_a_box_ahead():
    lateral = {}
    for side in (0.0, 1.0, -1.0):
        scene = _corridor([_crate(side)] if side else [])
        episode = simulate(scene, SimulationSettings(max_duration_s=25.0))
        assert episode.reached_goal and episode.summary()["obstacle_contact_steps"] == 0
        near = np.abs(episode.robot[:, 0] - 8.0) < 0.5
        lateral[side] = episode.robot[near, 1].mean()
        if side:  # it starts turning away well before the box
            before = (episode.robot[:, 0] > 3.0) & (episode.robot[:, 0] < 7.0)
            assert (-side * episode.robot[before, 2]).max() > 0.1
    assert abs(lateral[0.0]) < 0.05
    assert lateral[1.0] < -0.5 and lateral[-1.0] > 0.5


# ---------------------------------------------------------------- camera


def _red_mask(image: np.ndarray) -> np.ndarray:
    r, g, b = (image[..., i].astype(int) for i in range(3))
    return (r > 90) & (r > 2 * g) & (r > 2 * b)


def test_images_show_what_is_ahead_mirrored_with_the_obstacle():
    camera = Camera(320, 240)
    start = np.array([4.0, 0.0, 0.0])
    masks = {}
    for side in (1.0, -1.0):
        image = Renderer(_corridor([_crate(side)]), camera).render(start, np.zeros((0, 2)), np.zeros(0))
        assert image.shape == (240, 320, 3) and image.dtype == np.uint8
        masks[side] = _red_mask(image)
    columns = {side: np.nonzero(mask)[1].mean() for side, mask in masks.items()}
    assert columns[1.0] < 160 < columns[-1.0]  # a box on the left shows on the left
    mirrored = masks[1.0][:, ::-1]
    assert (mirrored & masks[-1.0]).sum() / (mirrored | masks[-1.0]).sum() > 0.9
    empty = Renderer(_corridor(), camera).render(start, np.zeros((0, 2)), np.zeros(0))
    assert not _red_mask(empty).any()


def test_people_are_drawn_in_front_of_what_they_hide():
    scene = _corridor([box("crate", (9.0, 0.0), (0.3, 1.4), 2.0, RED)])
    spec = PedestrianSpec(
        (6.0, 0.0), (6.0, 0.0), (6.0, 0.0), 1.2, 0.25, 1.75, (30, 60, 200), (30, 60, 200), (30, 60, 200)
    )
    scene = replace(scene, pedestrians=(spec,))
    renderer = Renderer(scene, Camera(320, 240))
    pose = np.array([3.0, 0.0, 0.0])
    alone = renderer.render(pose, np.array([[30.0, 0.0]]), np.zeros(1))  # the person far off, out of sight
    hidden = renderer.render(pose, np.array([[6.0, 0.0]]), np.zeros(1))
    middle = (slice(108, 122), slice(155, 165))
    assert _red_mask(alone[middle]).all() and not _red_mask(hidden[middle]).any()
    assert (hidden[middle][..., 2] > hidden[middle][..., 0]).all()  # blue clothes over the red crate


# ---------------------------------------------------------------- files


@pytest.mark.slow
def test_bags_read_back_with_their_rates_and_poses(corpora):
    names = sorted(p.name for p in (corpora / "scand").glob("*.bag"))
    assert names == ["A_Jackal_street_00001.bag", "A_Spot_corridor_00000.bag"]
    for index, robot in enumerate(["spot", "jackal"]):
        name = f"A_{robot.capitalize()}_{['corridor', 'street'][index]}_{index:05d}.bag"
        bag = ScandBag(corpora / "scand" / name)
        streams = bag.read_streams()
        assert bag.robot == robot and bag.image_topic == MAIN_TOPICS[robot].image
        assert bag.odom_topic == MAIN_TOPICS[robot].odom
        np.testing.assert_allclose(np.diff(streams.image_times), 0.1, atol=1e-6)
        np.testing.assert_allclose(np.diff(streams.pose_times), 0.05, atol=1e-6)
        episode = _simulated(index)
        np.testing.assert_allclose(streams.poses, episode.robot, atol=1e-9)
        assert len(streams.image_times) == len(episode.steps_at(10.0))
        first, last = bag.load_images([0, len(streams.image_times) - 1])
        assert first.shape == last.shape == (720, 1280, 3) and np.abs(first.astype(int) - last).mean() > 5


def test_recon_and_gnm_files_read_back(corpora):
    episode = _simulated(1)
    expected = episode.robot[episode.steps_at(4.0)]
    recon = ReconFile(corpora / "recon" / "jackal_street_00001.hdf5", native_fps=4.0)
    np.testing.assert_allclose(recon.read_streams().poses, expected, atol=1e-12)
    assert recon.load_images([0])[0].shape == (480, 640, 3)

    names = frozenset(p.name for p in (corpora / "gnm").iterdir() if p.is_dir())
    assert names == {"corridor_00000", "corridorF_00000", "street_00001", "streetF_00001"}
    gnm = GnmTrajectory(corpora / "gnm" / "street_00001", 4.0, all_names=names)
    twin = GnmTrajectory(corpora / "gnm" / "streetF_00001", 4.0, all_names=names)
    np.testing.assert_allclose(gnm.read_streams().poses, expected, atol=1e-12)
    np.testing.assert_allclose(twin.read_streams().poses, expected * [1, -1, -1], atol=1e-12)
    assert twin.split_group == gnm.split_group == "street_00001"
    image, flipped = gnm.load_images([3])[0], twin.load_images([3])[0]
    assert image.shape == (120, 160, 3) and np.abs(image[:, ::-1].astype(int) - flipped).mean() < 4


def test_manifest_records_family_seed_and_outcome(corpora):
    manifest = json.loads((corpora / "recon" / MANIFEST).read_text())
    assert manifest["families"] == ["corridor", "street"] and manifest["camera_fps"] == 4.0
    files = manifest["files"]
    assert [(f["file"], f["family"]) for f in files] == [
        ("jackal_corridor_00000.hdf5", "corridor"),
        ("jackal_street_00001.hdf5", "street"),
    ]
    assert files[1]["scene_seed"] == episode_scene(["corridor", "street"], 5, 1).seed
    assert files[1]["frames"] == len(_simulated(1).steps_at(4.0))
    twins = json.loads((corpora / "gnm" / MANIFEST).read_text())["files"]
    assert [f.get("twin_of") for f in twins] == [None, "corridor_00000", None, "street_00001"]


@pytest.mark.parametrize(("fmt", "episodes"), [("scand", 2), ("recon", 1), ("gnm", 1)])
@pytest.mark.slow
def test_same_seed_same_bytes(tmp_path, fmt, episodes):
    for run in ("a", "b"):
        cfg = WorldConfig(tmp_path / run, fmt, episodes, seed=9, max_duration_s=2.0, twins=fmt == "gnm")
        generate(cfg)
    files = sorted(p.relative_to(tmp_path / "a") for p in (tmp_path / "a").rglob("*") if p.is_file())
    assert len(files) >= 3
    for path in files:
        assert (tmp_path / "a" / path).read_bytes() == (tmp_path / "b" / path).read_bytes(), path


def test_cli(tmp_path, capsys):
    out = tmp_path / "gnm"
    args = [f"--output_dir={out}", "--format=gnm", "--episodes=1", "--families=office", "--max_duration_s=2"]
    main(args)
    assert json.loads((out / MANIFEST).read_text())["files"][0]["family"] == "office"
    assert "not empty" in refusal(capsys, main, args)
    main(args + ["--overwrite=true", "--image_size=320x240"])
    assert GnmTrajectory(out / "office_00000", 4.0).load_images([0])[0].shape == (240, 320, 3)
    foreign = tmp_path / "foreign"
    (foreign / "keep").mkdir(parents=True)
    assert "not written by autotraces-world" in refusal(
        capsys, main, [f"--output_dir={foreign}", "--overwrite=true"]
    )
    assert (foreign / "keep").is_dir()
    assert "unknown" in refusal(capsys, main, [f"--output_dir={tmp_path / 'x'}", "--families=corridor,beach"])
    assert "camera_fps" in refusal(capsys, main, [f"--output_dir={tmp_path / 'x'}", "--camera_fps=3"])


@pytest.mark.parametrize("fmt", ["scand", "recon", "gnm"])
@pytest.mark.slow
def test_world_converts_end_to_end(corpora, tmp_path, fmt):
    report = convert(
        ConvertConfig(
            source=fmt,
            raw_dir=corpora / fmt,
            output_dir=tmp_path / "data",
            use_videos=False,
            test_fraction=0.5,
            min_segment_frames=5,
        )
    )
    assert report["files_converted"] == report["files_found"] == (4 if fmt == "gnm" else 2)
    assert report["splits"]["train"]["written"] and report["splits"]["test"]["written"]
    assert report["frames"] >= 2 * 10
    assert not report["splits"]["val"]["written"]  # two recordings (groups): one train, one test
    info = json.loads((tmp_path / "data" / "train" / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.front"]["shape"][:2] == [120, 160]
    # The converted world follows the contract's episode ends: every action ends at the next pose, the last
    # one at the episode's final pose in the written file's odometry; the goal is 30 s ahead.
    reader = {
        "scand": ScandBag,
        "recon": lambda path: ReconFile(path, 4.0),
        "gnm": lambda p: GnmTrajectory(p, 4.0),
    }
    files = [
        corpora / fmt / entry["file"] for entry in json.loads((corpora / fmt / MANIFEST).read_text())["files"]
    ]
    odometry = raw_odometry({path.stem: reader[fmt](path) for path in files})
    frames = 0
    for split in ("train", "test"):
        root = tmp_path / "data" / split
        navigation = read_navigation_metadata(root)
        assert navigation["goal_horizon_s"] == 30.0 and navigation["goal_horizon_steps"] == 30
        frames += assert_actions_reach_next_poses(root, final_poses(root, odometry))
    assert frames == report["frames"]
