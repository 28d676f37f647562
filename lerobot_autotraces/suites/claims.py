"""The paper's orderings checked on a suite's test sets: holds, does not hold, or within noise.

Each claim "A beats B on a metric" is a paired comparison of the two methods' per-sample errors on the
same samples, with a bootstrap over recordings; it holds only where the interval excludes zero.
"""

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..eval.metrics import PAIRED_METRICS, compare_predictions
from ..eval.report import difference_cells

VERDICTS = ("holds", "does not hold", "within noise")


@dataclass
class ClaimSpec:
    # The method the claim says is better.
    better: str
    # The method it is said to beat.
    worse: str
    # Metric compared: L2, L1, FDE (lower is better) or IEAcc (higher is better).
    metric: str = "L2"
    # Where the claim comes from (shown in the table), e.g. "paper Table 1".
    source: str = ""


def check_claims(claims: list[ClaimSpec], evaluated: list[str]) -> None:
    """Refuse, before any training, a claim naming a method the suite does not evaluate or an unknown
    metric (names are case-sensitive: `l2` is not `L2`)."""
    metrics = list(PAIRED_METRICS)
    for claim in claims:
        said = f"claim {claim.better!r} beats {claim.worse!r}"
        missing = [name for name in (claim.better, claim.worse) if name not in evaluated]
        if missing:
            raise ValueError(
                f"{said}: {missing} not among the suite's evaluated methods {evaluated} (a claim compares "
                "two evaluated methods)"
            )
        if claim.metric not in metrics:
            raise ValueError(
                f"{said}: metric {claim.metric!r} is not one of {metrics} (metric names are case-sensitive)"
            )


def paired_verdict(difference: dict[str, Any]) -> str:
    """A paired difference (`PairedDifference.to_dict()`) read as a claim that the first method is better."""
    return "holds" if difference["beats"] else "does not hold" if difference["loses"] else "within noise"


def check_claim(claim: ClaimSpec, eval_dir: Path) -> dict[str, Any]:
    """Per horizon: the paired difference better - worse, its interval and the verdict."""
    differences = compare_predictions(
        eval_dir / claim.better, eval_dir / claim.worse, names=(claim.better, claim.worse)
    )
    horizons = {}
    for h, metrics in differences.items():
        d = metrics.get(claim.metric)
        if d is None:
            continue
        horizons[h] = {**d, "claim": paired_verdict(d)}
    return {
        "better": claim.better,
        "worse": claim.worse,
        "metric": claim.metric,
        "source": claim.source,
        "horizons": horizons,
    }


def claims_table(checked: list[dict[str, Any]]) -> str:
    """Markdown: one row per claim and horizon."""
    rows = [
        "| claim | source | T | difference | 95 % interval | recordings | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in checked:
        for h, d in sorted(c["horizons"].items(), key=lambda kv: int(kv[0])):
            difference, interval = difference_cells(d)
            rows.append(
                f"| {c['better']} beats {c['worse']} ({c['metric']}) | {c['source'] or '-'} | {h} | "
                f"{difference} | {interval} | {d['n_recordings']} | {d['claim']} |"
            )
    return "\n".join(rows)
