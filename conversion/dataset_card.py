"""README.md of a converted split: LeRobot's dataset card with the source, the contract and the settings."""

from pathlib import Path
from typing import Any

from lerobot.datasets.io_utils import load_info
from lerobot.datasets.utils import create_lerobot_dataset_card

# Where each source dataset comes from; its own terms of use apply to the converted data.
SOURCE_INFO = {
    "scand": {
        "title": "SCAND: Socially CompliAnt Navigation Dataset (Karnan et al., RA-L 2022)",
        "url": "https://www.cs.utexas.edu/~xiao/SCAND/SCAND.html",
        "paper": "https://arxiv.org/abs/2203.15041",
    },
    "recon": {
        "title": "RECON: Rapid Exploration for Open-World Navigation with Latent Goal Models "
        "(Shah et al., CoRL 2021)",
        "url": "https://sites.google.com/view/recon-robot",
        "paper": "https://arxiv.org/abs/2104.05859",
    },
    "gostanford": {
        "title": "GoStanford, from GONet (Hirose et al., IROS 2018), as processed for GNM",
        "url": "https://cvgl.stanford.edu/gonet/",
        "paper": "https://arxiv.org/abs/1803.03254",
    },
    "gnm": {
        "title": "a dataset in the GNM processed format (GNM: Shah et al., ICRA 2023)",
        "url": "https://github.com/robodhruv/drive-any-robot",
        "paper": "https://arxiv.org/abs/2210.03370",
    },
}


def _description(source: str, split: str, navigation: dict[str, Any], counts: dict[str, int]) -> str:
    info = SOURCE_INFO.get(source, {"title": source})
    L, fps, horizon = navigation["history_length"], navigation["fps"], navigation["goal_horizon_s"]
    goal = f"the goal {horizon} s ({navigation['goal_horizon_steps']} frames) ahead, or the episode's end"
    settings = "\n".join(f"- `{key}`: `{value}`" for key, value in navigation["conversion"].items())
    return f"""The **{split}** split of {info["title"]}, converted to the AutoTraces navigation contract by
`autotraces-convert` (AutoTraces for LeRobot). The source dataset's license and terms of use apply.

{counts["recordings"]} source recordings, {counts["episodes"]} episodes (one per continuous segment),
{counts["frames"]} frames at {fps} Hz; robot(s): {navigation["robot"]}. Train, val and test are split by
source recording, never by segment; `meta/episode_sources.jsonl` maps every episode to its file and time
span (`end_s`: the final pose, where the last frame's motion ends).

| key | shape | meaning |
|---|---|---|
| `observation.images.front` | {navigation["image_size"]} RGB | front camera, centre-cropped to 4:3, resized |
| `observation.state` | ({2 * L + 2},) | waypoints t-{L}..t-1, then {goal} |
| `action` | (3,) | (dx, dy, dyaw): the recorded motion from t to t+1, at every frame |
| `pose` | (3,) | odometry pose (x, y, yaw) in the recording's odometry frame |

Positions are metres in the robot frame at t: x forward, y left, origin at the robot. History before an
episode's start repeats its first pose. Composing the `action`s of t..t+k-1 gives the waypoint t+k. An
episode's final pose is not a frame: it ends the last frame's motion (and can be its goal), so no `action`
is an invented standstill.
`meta/navigation.json` records these conventions; AutoTraces checks it when training.

Conversion settings:
{settings}
"""


def card_fields(navigation: dict[str, Any], counts: dict[str, int]) -> dict[str, Any]:
    """What AutoTraces adds to LeRobot's dataset card (also passed to LeRobot's push, which rewrites it)."""
    source, split = navigation["source"], navigation["split"]
    info = SOURCE_INFO.get(source, {})
    return {
        "tags": ["navigation", "autotraces", source, split],
        "dataset_description": _description(source, split, navigation, counts),
        "url": info.get("url"),
        "paper": info.get("paper"),
    }


def write_dataset_card(root: Path, repo_id: str, navigation: dict[str, Any], counts: dict[str, int]) -> None:
    """Write root/README.md (LeRobot's card template, tagged for navigation)."""
    card = create_lerobot_dataset_card(
        dataset_info=load_info(root), repo_id=repo_id, **card_fields(navigation, counts)
    )
    card.save(root / "README.md")
