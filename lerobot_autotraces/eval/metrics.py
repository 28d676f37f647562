"""The paper's open-loop metrics (section 4.1): L2, L1, FDE, IEAcc, TPR, L2@S, L1@S."""

from dataclasses import dataclass, field

import numpy as np


@dataclass
class HorizonAccumulator:
    """Collects per-sample errors at one horizon T; `summary()` gives the metrics.json entry."""

    horizon: int
    l2: list[float] = field(default_factory=list)
    l1: list[float] = field(default_factory=list)
    fde: list[float] = field(default_factory=list)
    executed: list[bool] = field(default_factory=list)
    tokens: list[int] = field(default_factory=list)

    def add(self, predicted: np.ndarray, truth: np.ndarray, executed: np.ndarray, tokens: np.ndarray) -> None:
        """predicted, truth: (B, T, 2) metres; executed: (B,) bool; tokens: (B,) generated tokens."""
        error = predicted[:, : self.horizon] - truth[:, : self.horizon]
        distance = np.linalg.norm(error, axis=-1)
        self.l2.extend(distance.mean(axis=1).tolist())
        self.l1.extend(np.abs(error).sum(axis=-1).mean(axis=1).tolist())
        self.fde.extend(distance[:, -1].tolist())
        self.executed.extend(bool(e) for e in executed)
        self.tokens.extend(int(t) for t in tokens)

    def summary(self) -> dict[str, float | int | None]:
        ok = np.asarray(self.executed, dtype=bool)
        l2, l1 = np.asarray(self.l2), np.asarray(self.l1)

        def mean(values: np.ndarray) -> float | None:
            return float(values.mean()) if values.size else None

        return {
            "L2": mean(l2),
            "L1": mean(l1),
            "FDE": mean(np.asarray(self.fde)),
            "IEAcc": mean(ok.astype(float)),
            "TPR": mean(np.asarray(self.tokens, dtype=float)),
            "L2@S": mean(l2[ok]) if ok.size else None,
            "L1@S": mean(l1[ok]) if ok.size else None,
            "n": len(self.l2),
        }


def percentile_ms(seconds: list[float], q: float) -> float:
    """Percentile of per-trajectory latencies, in milliseconds (NaN-free: 0 with no samples)."""
    return float(np.percentile(np.asarray(seconds) * 1000.0, q)) if seconds else 0.0
