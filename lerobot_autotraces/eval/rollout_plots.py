"""Top-down plots of closed-loop episodes: the robot's path, the people's tracks, the goals."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Polygon, Rectangle  # noqa: E402

from ..envs.social_metrics import EpisodeLog  # noqa: E402
from ..envs.top_down import footprint  # noqa: E402


def outcome(metrics: dict) -> str:
    if metrics["success"]:
        return f"success in {metrics['time_s']:.0f} s"
    if metrics["collision_person"]:
        return "hit a person"
    if metrics["collision_obstacle"]:
        return "hit an obstacle"
    return "timeout"


def draw_episode(ax, log: EpisodeLog, title: str) -> None:
    """One episode on `ax`: obstacles, people's tracks (grey, dot at the end), robot path, goals."""
    xmin, ymin, xmax, ymax = log.scene.bounds
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=1.0, color="0.4"))
    for obstacle in log.scene.obstacles:
        ax.add_patch(Polygon(footprint(obstacle), closed=True, color="0.45"))
    for person in range(log.people.shape[1]):
        track = log.people[:, person]
        ax.plot(track[:, 0], track[:, 1], color="tab:orange", lw=0.6, alpha=0.5)
        ax.plot(*track[-1], "o", color="tab:orange", ms=2.5)
    ax.plot(log.robot[:, 0], log.robot[:, 1], color="tab:blue", lw=1.8, label="robot")
    ax.plot(*log.robot[0, :2], "s", color="tab:blue", ms=5)
    goals = log.goals
    ax.plot(goals[:, 0], goals[:, 1], "x", color="tab:green", ms=8, mew=2, label="goals")
    ax.set_aspect("equal")
    ax.set_xlim(xmin - 1, xmax + 1)
    ax.set_ylim(ymin - 1, ymax + 1)
    ax.set_title(title, fontsize=8)
    ax.tick_params(labelsize=6)


def plot_rollouts(episodes: list[tuple[EpisodeLog, str]], path: Path, columns: int = 3) -> None:
    """A grid of episodes, each titled (seed and outcome)."""
    rows = int(np.ceil(len(episodes) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 3.4 * rows), squeeze=False)
    for ax, (log, title) in zip(axes.flat, episodes, strict=False):
        draw_episode(ax, log, title)
    for ax in axes.flat[len(episodes) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
