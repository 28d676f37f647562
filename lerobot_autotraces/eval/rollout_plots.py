"""Top-down plots of closed-loop episodes: the robot's path, the people's tracks, the goals."""

from dataclasses import dataclass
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


@dataclass
class RolloutPicture:
    """What the top-down picture of one episode shows, kept on disk so a resumed run draws it again."""

    # Walkable area (xmin, ymin, xmax, ymax), metres.
    bounds: np.ndarray
    # Footprint polygon (N, 2) of each obstacle.
    obstacles: list[np.ndarray]
    # Robot pose (x, y, yaw) per world step (n, 3).
    robot: np.ndarray
    # Pedestrian positions per world step (n, P, 2).
    people: np.ndarray
    # The scene's goals in order (G, 2).
    goals: np.ndarray
    title: str

    @classmethod
    def of(cls, log: EpisodeLog, title: str) -> "RolloutPicture":
        obstacles = [footprint(obstacle) for obstacle in log.scene.obstacles]
        return cls(np.asarray(log.scene.bounds, float), obstacles, log.robot, log.people, log.goals, title)

    def save(self, path: Path) -> None:
        sizes = np.array([len(polygon) for polygon in self.obstacles], dtype=np.int64)
        polygons = np.concatenate(self.obstacles) if self.obstacles else np.zeros((0, 2))
        np.savez(
            path,
            bounds=self.bounds,
            obstacles=polygons,
            obstacle_sizes=sizes,
            robot=self.robot.astype(np.float32),
            people=self.people.astype(np.float32),
            goals=self.goals,
            title=np.array(self.title),
        )

    @classmethod
    def load(cls, path: Path) -> "RolloutPicture":
        with np.load(path, allow_pickle=False) as saved:
            ends = np.cumsum(saved["obstacle_sizes"])[:-1]
            obstacles = np.split(saved["obstacles"], ends) if len(saved["obstacle_sizes"]) else []
            arrays = [saved[key] for key in ("robot", "people", "goals")]
            return cls(saved["bounds"], obstacles, *arrays, str(saved["title"]))


def draw_episode(ax, picture: RolloutPicture) -> None:
    """One episode on `ax`: obstacles, people's tracks (orange, dot at the end), robot path, goals."""
    xmin, ymin, xmax, ymax = picture.bounds
    ax.add_patch(Rectangle((xmin, ymin), xmax - xmin, ymax - ymin, fill=False, lw=1.0, color="0.4"))
    for polygon in picture.obstacles:
        ax.add_patch(Polygon(polygon, closed=True, color="0.45"))
    for person in range(picture.people.shape[1]):
        track = picture.people[:, person]
        ax.plot(track[:, 0], track[:, 1], color="tab:orange", lw=0.6, alpha=0.5)
        ax.plot(*track[-1], "o", color="tab:orange", ms=2.5)
    ax.plot(picture.robot[:, 0], picture.robot[:, 1], color="tab:blue", lw=1.8, label="robot")
    ax.plot(*picture.robot[0, :2], "s", color="tab:blue", ms=5)
    goals = picture.goals
    ax.plot(goals[:, 0], goals[:, 1], "x", color="tab:green", ms=8, mew=2, label="goals")
    ax.set_aspect("equal")
    ax.set_xlim(xmin - 1, xmax + 1)
    ax.set_ylim(ymin - 1, ymax + 1)
    ax.set_title(picture.title, fontsize=8)
    ax.tick_params(labelsize=6)


def plot_rollouts(pictures: list[RolloutPicture], path: Path, columns: int = 3) -> None:
    """A grid of episodes, each titled (seed and outcome)."""
    rows = int(np.ceil(len(pictures) / columns))
    fig, axes = plt.subplots(rows, columns, figsize=(4 * columns, 3.4 * rows), squeeze=False)
    for ax, picture in zip(axes.flat, pictures, strict=False):
        draw_episode(ax, picture)
    for ax in axes.flat[len(pictures) :]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
