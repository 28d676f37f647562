"""The paper's open-loop metrics (section 4.1): L2, L1, FDE, IEAcc, TPR, L2@S, L1@S, with cluster-bootstrap
confidence intervals and paired comparisons, and the spread of a method's predictions beside the truth's.

The samples of one recording are consecutive frames of one drive: their errors are strongly correlated,
so treating them as independent makes intervals far too narrow. Every interval here resamples whole
clusters (recordings, else episodes) with replacement and takes the percentile interval of the mean.
"""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# A goal closer than this to one of the targets counts as one of them (metres).
GOAL_TOLERANCE_M = 1e-3
# Metrics with an interval, and whether lower is better (IEAcc is a success rate).
INTERVAL_METRICS = ("L2", "L1", "FDE", "IEAcc", "L2@S", "L1@S")
PAIRED_METRICS = {"L2": True, "L1": True, "FDE": True, "IEAcc": False}
# Bootstrap draws held in memory at once (resamples x clusters).
_BLOCK_CELLS = 2_000_000


class EvalError(ValueError):
    """An input the evaluation refuses; `autotraces-eval` prints it as one line and exits non-zero."""


@dataclass
class Bootstrap:
    """Settings of the cluster bootstrap; a fixed seed makes every interval reproducible."""

    resamples: int = 2000
    seed: int = 0
    level: float = 0.95


def sample_errors(predicted: np.ndarray, truth: np.ndarray, horizon: int) -> dict[str, np.ndarray]:
    """Per-sample L2, L1 and FDE over the first `horizon` points: (B, T, 2) each -> (B,) each."""
    error = predicted[:, :horizon] - truth[:, :horizon]
    distance = np.linalg.norm(error, axis=-1)
    return {
        "L2": distance.mean(axis=1),
        "L1": np.abs(error).sum(axis=-1).mean(axis=1),
        "FDE": distance[:, -1],
    }


def prediction_spread(predicted: np.ndarray, truth: np.ndarray) -> dict[str, Any]:
    """Spread across samples of the T-th waypoint, predicted (N, 2) beside the truth's (N, 2), metres.

    Standard deviations (population) of x and y, their Euclidean totals sqrt(var_x + var_y), and the
    ratio predicted / truth: a method that writes one trajectory whatever it sees has spread 0 and
    ratio 0, however plausible its L2. The ratio is None when the truth does not spread at all.
    """
    predicted, truth = np.asarray(predicted, dtype=float), np.asarray(truth, dtype=float)
    if predicted.shape != truth.shape or predicted.ndim != 2 or predicted.shape[-1] != 2:
        raise ValueError(f"spread needs (N, 2) points: predicted {predicted.shape}, truth {truth.shape}.")
    n = int(predicted.shape[0])
    if n == 0:
        keys = ("pred_std_x", "pred_std_y", "truth_std_x", "truth_std_y", "pred_std", "truth_std", "ratio")
        return {**dict.fromkeys(keys), "n": 0}
    pred_std, truth_std = predicted.std(axis=0), truth.std(axis=0)
    pred_total, truth_total = float(np.hypot(*pred_std)), float(np.hypot(*truth_std))
    return {
        "pred_std_x": float(pred_std[0]),
        "pred_std_y": float(pred_std[1]),
        "truth_std_x": float(truth_std[0]),
        "truth_std_y": float(truth_std[1]),
        "pred_std": pred_total,
        "truth_std": truth_total,
        "ratio": pred_total / truth_total if truth_total > 0 else None,
        "n": n,
    }


def goal_in_targets(goal: np.ndarray, truth: np.ndarray, horizon: int) -> np.ndarray:
    """(B,) bool: the goal (B, 2) lies within GOAL_TOLERANCE_M of one of the first `horizon` targets.

    Where it does, a method can score by copying the goal: the share says how much of a score that can be.
    """
    distance = np.linalg.norm(truth[:, :horizon] - goal[:, None, :], axis=-1)
    return distance.min(axis=1) <= GOAL_TOLERANCE_M


def _cluster_codes(clusters: np.ndarray) -> tuple[np.ndarray, int]:
    _, codes = np.unique(np.asarray(clusters), return_inverse=True)
    return codes.reshape(-1), int(codes.max()) + 1 if codes.size else 0


def bootstrap_means(values: np.ndarray, clusters: np.ndarray, bootstrap: Bootstrap) -> np.ndarray:
    """Means of `values` over `bootstrap.resamples` cluster resamples (clusters drawn with replacement).

    A drawn cluster brings all its samples, so the resampled mean is sum of drawn sums / drawn counts.
    """
    codes, k = _cluster_codes(clusters)
    sums = np.bincount(codes, weights=values, minlength=k)
    counts = np.bincount(codes, minlength=k).astype(float)
    rng = np.random.default_rng(bootstrap.seed)
    means = np.empty(bootstrap.resamples)
    block = max(1, _BLOCK_CELLS // max(k, 1))
    for start in range(0, bootstrap.resamples, block):
        size = min(block, bootstrap.resamples - start)
        draws = rng.integers(0, k, size=(size, k)) + (np.arange(size) * k)[:, None]
        weights = np.bincount(draws.reshape(-1), minlength=size * k).reshape(size, k)
        means[start : start + size] = (weights @ sums) / (weights @ counts)
    return means


def cluster_bootstrap_ci(
    values: np.ndarray, clusters: np.ndarray, bootstrap: Bootstrap | None = None
) -> list[float] | None:
    """Percentile interval of the mean of `values` by resampling clusters; NaN values are left out.

    None with fewer than two clusters: one recording says nothing about the spread between recordings.
    """
    bootstrap = bootstrap or Bootstrap()
    values = np.asarray(values, dtype=float).reshape(-1)
    clusters = np.asarray(clusters).reshape(-1)
    if values.shape != clusters.shape:
        raise ValueError(f"{values.size} values but {clusters.size} cluster ids.")
    keep = np.isfinite(values)
    values, clusters = values[keep], clusters[keep]
    if np.unique(clusters).size < 2:
        return None
    means = bootstrap_means(values, clusters, bootstrap)
    tail = 50.0 * (1.0 - bootstrap.level)
    low, high = np.percentile(means, [tail, 100.0 - tail])
    return [float(low), float(high)]


@dataclass
class PairedDifference:
    """Mean of a - b over the same samples, with its cluster-bootstrap interval."""

    mean: float | None
    ci: list[float] | None
    n: int
    n_clusters: int
    lower_is_better: bool = True

    @property
    def beats(self) -> bool:
        """a is better than b: the whole interval lies on a's better side of zero."""
        if self.ci is None:
            return False
        return self.ci[1] < 0.0 if self.lower_is_better else self.ci[0] > 0.0

    @property
    def loses(self) -> bool:
        """b is better than a, by the same rule."""
        if self.ci is None:
            return False
        return self.ci[0] > 0.0 if self.lower_is_better else self.ci[1] < 0.0

    def verdict(self, a: str = "a", b: str = "b") -> str:
        if self.beats:
            return f"{a} beats {b}"
        if self.loses:
            return f"{b} beats {a}"
        return "no significant difference"

    def to_dict(self, a: str = "a", b: str = "b") -> dict[str, Any]:
        return {
            "difference": self.mean,
            "difference_ci": self.ci,
            "n": self.n,
            "n_recordings": self.n_clusters,
            "lower_is_better": self.lower_is_better,
            "beats": self.beats,
            "loses": self.loses,
            "verdict": self.verdict(a, b),
        }


def paired_difference(
    a: np.ndarray,
    b: np.ndarray,
    clusters: np.ndarray,
    *,
    lower_is_better: bool = True,
    bootstrap: Bootstrap | None = None,
) -> PairedDifference:
    """Paired comparison of two methods' per-sample values (the same samples, in the same order).

    The difference a - b is taken per sample, so what both methods find hard cancels out; its mean's
    interval resamples `clusters` (recording ids). `beats` is true only when the interval excludes zero
    on a's better side. Samples where either value is NaN (too few real future steps) are left out.
    """
    a = np.asarray(a, dtype=float).reshape(-1)
    b = np.asarray(b, dtype=float).reshape(-1)
    clusters = np.asarray(clusters).reshape(-1)
    if not a.shape == b.shape == clusters.shape:
        raise ValueError(
            f"paired values need equal lengths: a {a.size}, b {b.size}, clusters {clusters.size}."
        )
    keep = np.isfinite(a) & np.isfinite(b)
    difference, kept = a[keep] - b[keep], clusters[keep]
    return PairedDifference(
        mean=float(difference.mean()) if difference.size else None,
        ci=cluster_bootstrap_ci(difference, kept, bootstrap),
        n=int(difference.size),
        n_clusters=int(np.unique(kept).size),
        lower_is_better=lower_is_better,
    )


def _load_predictions(source: dict[str, np.ndarray] | str | Path) -> dict[str, np.ndarray]:
    if isinstance(source, dict):
        return source
    path = Path(source)
    path = path / "predictions.npz" if path.is_dir() else path
    if not path.is_file():
        raise EvalError(f"{path} does not exist: compare against an autotraces-eval output folder.")
    with np.load(path) as arrays:
        return dict(arrays)


def compare_predictions(
    a: dict[str, np.ndarray] | str | Path,
    b: dict[str, np.ndarray] | str | Path,
    *,
    names: tuple[str, str] = ("a", "b"),
    bootstrap: Bootstrap | None = None,
) -> dict[str, dict[str, dict[str, Any]]]:
    """Paired differences (a - b) of L2, L1, FDE and IEAcc per common horizon, from two predictions.npz.

    `a`, `b`: predictions.npz paths, eval output folders or their loaded arrays. Both must cover the same
    dataset frames (`index`) with the same recording ids (`cluster`); b is reordered to a's order.
    Returns {"5": {"L2": PairedDifference.to_dict(), ...}, ...}.
    """
    arrays_a, arrays_b = _load_predictions(a), _load_predictions(b)
    for label, arrays in zip(names, (arrays_a, arrays_b), strict=True):
        missing = {"index", "cluster"} - set(arrays)
        if missing:
            raise EvalError(
                f"the predictions of {label} lack {sorted(missing)}: they were written by an older "
                "autotraces-eval; evaluate that method again."
            )
    index_a, index_b = arrays_a["index"], arrays_b["index"]
    if set(index_a.tolist()) != set(index_b.tolist()) or index_a.size != index_b.size:
        raise EvalError(
            f"{names[0]} was evaluated on {index_a.size} samples and {names[1]} on {index_b.size} other or "
            "partly other samples; a paired comparison needs the same samples (same dataset, --max_samples)."
        )
    order = np.argsort(index_b)[np.searchsorted(np.sort(index_b), index_a)]
    if not np.array_equal(arrays_a["cluster"], arrays_b["cluster"][order]):
        raise EvalError(f"{names[0]} and {names[1]} name different recordings for the same samples.")
    horizons_a = {int(k.split("_", 1)[1]) for k in arrays_a if k.startswith("L2_")}
    horizons_b = {int(k.split("_", 1)[1]) for k in arrays_b if k.startswith("L2_")}
    result: dict[str, dict[str, dict[str, Any]]] = {}
    for h in sorted(horizons_a & horizons_b):
        row = {}
        for metric, lower_is_better in PAIRED_METRICS.items():
            key = f"{metric}_{h}"
            if key not in arrays_a or key not in arrays_b:
                continue
            row[metric] = paired_difference(
                arrays_a[key],
                arrays_b[key][order],
                arrays_a["cluster"],
                lower_is_better=lower_is_better,
                bootstrap=bootstrap,
            ).to_dict(*names)
        result[str(h)] = row
    return result


@dataclass
class HorizonAccumulator:
    """Collects per-sample errors at one horizon T; `summary()` gives the metrics.json entry."""

    horizon: int
    l2: list[float] = field(default_factory=list)
    l1: list[float] = field(default_factory=list)
    fde: list[float] = field(default_factory=list)
    executed: list[bool] = field(default_factory=list)
    tokens: list[int] = field(default_factory=list)
    goal_hits: list[bool] = field(default_factory=list)
    clusters: list[str] = field(default_factory=list)

    def add(
        self,
        predicted: np.ndarray,
        truth: np.ndarray,
        executed: np.ndarray,
        tokens: np.ndarray,
        goal: np.ndarray | None = None,
        clusters: np.ndarray | None = None,
    ) -> None:
        """predicted, truth: (B, T, 2) metres; executed: (B,) bool; tokens: (B,) generated tokens;
        goal: (B, 2) robot frame; clusters: (B,) recording ids (for the intervals)."""
        errors = sample_errors(predicted, truth, self.horizon)
        self.l2.extend(errors["L2"].tolist())
        self.l1.extend(errors["L1"].tolist())
        self.fde.extend(errors["FDE"].tolist())
        self.executed.extend(bool(e) for e in executed)
        self.tokens.extend(int(t) for t in tokens)
        if goal is not None:
            self.goal_hits.extend(goal_in_targets(goal, truth, self.horizon).tolist())
        if clusters is not None:
            self.clusters.extend(str(c) for c in clusters)

    def summary(self, bootstrap: Bootstrap | None = None) -> dict[str, Any]:
        """Means, and with `bootstrap` and cluster ids their intervals (`<metric>_ci`, else None)."""
        ok = np.asarray(self.executed, dtype=bool)
        l2, l1 = np.asarray(self.l2), np.asarray(self.l1)
        values = {
            "L2": l2,
            "L1": l1,
            "FDE": np.asarray(self.fde),
            "IEAcc": ok.astype(float),
            "L2@S": l2[ok] if ok.size else l2[:0],
            "L1@S": l1[ok] if ok.size else l1[:0],
        }
        clusters = np.asarray(self.clusters) if len(self.clusters) == len(self.l2) else None
        cluster_of = {
            "L2": clusters,
            "L1": clusters,
            "FDE": clusters,
            "IEAcc": clusters,
            "L2@S": None if clusters is None else clusters[ok],
            "L1@S": None if clusters is None else clusters[ok],
        }

        def mean(v: np.ndarray) -> float | None:
            return float(v.mean()) if v.size else None

        row: dict[str, Any] = {}
        for metric in INTERVAL_METRICS:
            row[metric] = mean(values[metric])
            found = cluster_of[metric]
            use = bootstrap is not None and found is not None and values[metric].size > 0
            row[f"{metric}_ci"] = cluster_bootstrap_ci(values[metric], found, bootstrap) if use else None
        row["TPR"] = mean(np.asarray(self.tokens, dtype=float))
        hits = np.asarray(self.goal_hits, dtype=float)
        row["goal_in_targets"] = mean(hits) if hits.size == len(self.l2) else None
        row["n"] = len(self.l2)
        row["n_recordings"] = int(np.unique(clusters).size) if clusters is not None else None
        return row


def percentile_ms(seconds: list[float], q: float) -> float:
    """Percentile of per-trajectory latencies, in milliseconds (NaN-free: 0 with no samples)."""
    return float(np.percentile(np.asarray(seconds) * 1000.0, q)) if seconds else 0.0
