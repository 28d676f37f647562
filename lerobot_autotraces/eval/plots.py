"""Fig. 6-style cases (top-down and, with known intrinsics, on the camera frame) and L2 against horizon."""

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from ..camera import CameraModel  # noqa: E402
from ..cot.meta_actions import dominant_motion, meta_actions  # noqa: E402
from ..dataset_contract import IMAGE_KEY  # noqa: E402

MOTIONS = ("straight", "left", "right", "zigzag")
METHOD_COLOURS = ("tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _bends_one_way(path: np.ndarray, motion: str, tolerance_m: float = 0.05) -> bool:
    """Whether a turn's every sideways step goes its way: a "right" path that first heads left misleads."""
    if motion not in ("left", "right"):
        return True
    sideways = np.diff(np.concatenate([[0.0], path[:, 1]]))  # y is left in the robot frame
    return bool(((1.0 if motion == "left" else -1.0) * sideways >= -tolerance_m).all())


def choose_cases(truth: np.ndarray, valid: np.ndarray, horizon: int) -> dict[str, int]:
    """One sample per motion class (by the ground truth's meta-actions): the longest path of its class,
    among those that turn one way only when the class has any."""
    best: dict[str, tuple[bool, float, int]] = {}
    for i in np.flatnonzero(valid >= horizon):
        path = truth[i, :horizon]
        motion = dominant_motion(meta_actions(path))
        length = float(np.linalg.norm(np.diff(np.vstack([[0, 0], path]), axis=0), axis=1).sum())
        key = (_bends_one_way(path, motion), length, int(i))
        if motion not in best or key[:2] > best[motion][:2]:
            best[motion] = key
    return {m: best[m][2] for m in MOTIONS if m in best}


def plot_cases(
    methods: dict[str, dict[str, np.ndarray]],
    reference: dict[str, np.ndarray],
    horizons: list[int],
    path: Path,
    camera: CameraModel | None = None,
    dataset=None,
) -> None:
    """History red, ground truth blue, one colour per method; a column per motion class."""
    horizon = max(horizons)
    cases = choose_cases(reference["truth"], reference["valid"], horizon)
    if not cases:
        horizon = min(horizons)
        cases = choose_cases(reference["truth"], reference["valid"], horizon)
    if not cases:
        return
    rows = 2 if camera and dataset is not None else 1
    fig, axes = plt.subplots(rows, len(cases), figsize=(4 * len(cases), 4 * rows), squeeze=False)
    for col, (motion, i) in enumerate(cases.items()):
        ax = axes[0, col]
        history = np.vstack([reference["history"][i], [[0.0, 0.0]]])
        truth = np.vstack([[0.0, 0.0], reference["truth"][i, :horizon]])
        ax.plot(history[:, 1], history[:, 0], "o-", color="tab:red", ms=3, label="history")
        # The truth is drawn wide and under the predictions, which stay thin and see-through on top of it:
        # a prediction that matches it no longer hides it.
        truth_style = {"color": "tab:blue", "ms": 5, "lw": 4, "alpha": 0.45}
        ax.plot(truth[:, 1], truth[:, 0], "o-", label="ground truth", **truth_style)
        for k, (name, arrays) in enumerate(methods.items()):
            if f"pred_{horizon}" not in arrays:  # a method evaluated at fewer horizons
                continue
            pred = np.vstack([[0.0, 0.0], arrays[f"pred_{horizon}"][i, :horizon]])
            ax.plot(
                pred[:, 1],
                pred[:, 0],
                "o--",
                color=METHOD_COLOURS[k % len(METHOD_COLOURS)],
                ms=2,
                lw=1.2,
                alpha=0.9,
                label=name,
            )
        ax.set_title(f"{motion} (T={horizon}, frame {int(reference['index'][i])})")
        # y points left: invert the axis so the plot reads as seen from above, facing forward.
        ax.invert_xaxis()
        ax.set_xlabel("left <- y (m) -> right")
        ax.set_ylabel("x forward (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        if rows == 2:
            _draw_on_frame(
                axes[1, col], dataset, int(reference["index"][i]), camera, reference, methods, i, horizon
            )
    axes[0, 0].legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _draw_on_frame(ax, dataset, index, camera, reference, methods, i, horizon) -> None:
    frame = dataset[index][IMAGE_KEY]
    frame = frame[-1] if frame.ndim == 4 else frame
    ax.imshow(frame.permute(1, 2, 0).numpy())
    for points, colour in [
        (reference["history"][i], "tab:red"),
        (reference["truth"][i, :horizon], "tab:blue"),
        *[
            (arrays[f"pred_{horizon}"][i, :horizon], METHOD_COLOURS[k % len(METHOD_COLOURS)])
            for k, arrays in enumerate(methods.values())
            if f"pred_{horizon}" in arrays
        ],
    ]:
        pixels = camera.project_ahead(points, near_m=0.2)
        if len(pixels):
            ax.plot(pixels[:, 0], pixels[:, 1], "o-", color=colour, ms=2)
    ax.set_xlim(0, frame.shape[-1])
    ax.set_ylim(frame.shape[-2], 0)
    ax.axis("off")


def plot_l2_against_horizon(results: list[dict], path: Path) -> None:
    """L2 (m) against T, one line per method."""
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for k, r in enumerate(results):
        pairs = sorted((int(h), row["L2"]) for h, row in r["horizons"].items() if row["L2"] is not None)
        if pairs:
            ax.plot(
                *zip(*pairs, strict=True),
                "o-",
                color=METHOD_COLOURS[k % len(METHOD_COLOURS)],
                label=r["policy"],
            )
    ax.set_xlabel("horizon T (steps)")
    ax.set_ylabel("L2 (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _progress(points: list[dict]) -> tuple[list[int], str]:
    """The x values of a curve: samples seen (steps x batch size) when every point knows them, else steps."""
    if points and all(p.get("samples") is not None for p in points):
        return [p["samples"] for p in points], "training samples seen (steps x batch size)"
    return [p["step"] for p in points], "training step"


def _interval_bars(values: np.ndarray, ci: list | None) -> np.ndarray:
    bounds = np.array([c if c is not None else [v, v] for v, c in zip(values, ci, strict=True)])
    return np.stack([values - bounds[:, 0], bounds[:, 1] - values])


def _curve_panel(ax, curves: dict[str, list[dict]], metric: str, fmt: str, colours: dict) -> None:
    """One line per method of `metric` against progress, its 95 % interval (`<metric>_ci`) as bars."""
    labels = set()
    for name, points in curves.items():
        points = [p for p in points if p[metric] is not None]
        if not points:
            continue
        x, label = _progress(points)
        labels.add(label)
        values = np.array([p[metric] for p in points])
        yerr = _interval_bars(values, [p[f"{metric}_ci"] for p in points])
        ax.errorbar(x, values, yerr=yerr, fmt=fmt, color=colours[name], capsize=3, label=name)
    ax.set_xlabel(" / ".join(sorted(labels)) or "training step")


def plot_learning_curves(
    curves: dict[str, list[dict]],
    horizon: int,
    path: Path,
    closed_loop: dict[str, list[dict]] | None = None,
    closed_loop_tasks: list[str] | None = None,
) -> None:
    """Validation L2 (m) at horizon T against training samples seen, one line per method, 95 % intervals
    as bars; with `closed_loop`, beside it the closed-loop success on validation seeds of
    `closed_loop_tasks` at the same checkpoints."""
    panels = 2 if closed_loop else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 3.8), squeeze=False)
    colours = {
        name: METHOD_COLOURS[k % len(METHOD_COLOURS)]
        for k, name in enumerate({**curves, **(closed_loop or {})})
    }
    ax = axes[0, 0]
    _curve_panel(ax, curves, "L2", "o-", colours)
    ax.set_ylabel(f"validation L2 at T={horizon} (m)")
    ax.set_title("open loop (validation split)", fontsize=9)
    if closed_loop:
        ax = axes[0, 1]
        _curve_panel(ax, closed_loop, "success", "s-", colours)
        episodes = {p["episodes"] for points in closed_loop.values() for p in points}
        where = ", ".join(closed_loop_tasks or [])
        ax.set_ylabel("closed-loop success")
        ax.set_ylim(-0.05, 1.05)
        ax.set_title(f"closed loop, validation seeds ({where}; {'/'.join(map(str, sorted(episodes)))} "
                     "episodes a point)", fontsize=9)  # fmt: skip
    for ax in axes[0]:
        ax.grid(alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
