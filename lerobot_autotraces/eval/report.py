"""Tables laid out like the paper's (Tables 1-3): methods as rows, L2 / L1 per horizon, each mean with its
95 % cluster-bootstrap interval, so a difference smaller than the interval is not read as a ranking; then the
spread of each method's predictions beside the truth's and its input sensitivity, so a method that writes
one trajectory whatever it sees is seen at once."""

import csv
from pathlib import Path

COLUMNS = ("L2", "L1", "FDE", "IEAcc", "TPR", "L2@S", "L1@S", "goal_in_targets", "n", "n_recordings")
# Columns with a `<name>_ci` interval in metrics.json.
CI_COLUMNS = ("L2", "L1", "FDE", "IEAcc", "L2@S", "L1@S")
SPREAD_COLUMNS = ("pred_std_x", "pred_std_y", "truth_std_x", "truth_std_y", "pred_std", "truth_std", "ratio")
WITHHELD_INPUTS = ("camera", "history", "goal")  # as eval/sensitivity.py withholds them


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def _pm(row: dict, key: str) -> str:
    """'0.379 ± 0.040': the mean and half the interval's width (the interval itself is in metrics.json)."""
    ci = row.get(f"{key}_ci")
    if row.get(key) is None or ci is None:
        return _fmt(row.get(key))
    return f"{_fmt(row[key])} ± {(ci[1] - ci[0]) / 2:.3f}"


def _interval(row: dict, key: str) -> str:
    """'0.379 [0.341, 0.420]': the mean and its percentile interval (not symmetric in general)."""
    ci = row.get(f"{key}_ci")
    if row.get(key) is None or ci is None:
        return _fmt(row.get(key))
    return f"{_fmt(row[key])} [{_fmt(ci[0])}, {_fmt(ci[1])}]"


def paper_table(results: list[dict]) -> str:
    """Markdown: | Method | T=5 L2 | T=5 L1 | ... | (the layout of the paper's Table 1), mean ± half-CI."""
    horizons = sorted({int(h) for r in results for h in r["horizons"]})
    head = "| Method | " + " | ".join(f"T={h} L2 (m) | T={h} L1 (m)" for h in horizons) + " |"
    rule = "|---|" + "---|---|" * len(horizons)
    rows = []
    for r in results:
        cells = []
        for h in horizons:
            row = r["horizons"].get(str(h), {})
            cells += [_pm(row, "L2"), _pm(row, "L1")]
        rows.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def detail_table(results: list[dict]) -> str:
    """Markdown: every metric per method and horizon ([95 % interval]), with latency."""
    head = "| Method | T | " + " | ".join(COLUMNS) + " | latency p50 (ms) | latency p95 (ms) |"
    rule = "|---|---|" + "---|" * (len(COLUMNS) + 2)
    rows = []
    for r in results:
        for h, row in sorted(r["horizons"].items(), key=lambda kv: int(kv[0])):
            cells = [_interval(row, c) if c in CI_COLUMNS else _fmt(row.get(c)) for c in COLUMNS]
            latency = [_fmt(r["latency_ms"]["p50"], 1), _fmt(r["latency_ms"]["p95"], 1)]
            rows.append(f"| {r['policy']} | {h} | " + " | ".join(cells + latency) + " |")
    return "\n".join([head, rule, *rows])


def _by_horizon(section: dict | None) -> list[tuple[str, dict]]:
    return sorted((section or {}).items(), key=lambda kv: int(kv[0]))


def spread_table(results: list[dict]) -> str:
    """Markdown: per method and T, the std across samples of the T-th predicted waypoint and the truth's."""
    head = (
        "| Method | T | pred std x (m) | pred std y (m) | truth std x (m) | truth std y (m) | "
        "pred std (m) | truth std (m) | ratio | n |"
    )
    rows = [head, "|---|---|" + "---|" * 8]
    for r in results:
        for h, row in _by_horizon(r.get("spread")):
            cells = [_fmt(row.get(c)) for c in SPREAD_COLUMNS] + [_fmt(row.get("n"))]
            rows.append(f"| {r['policy']} | {h} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _moved(row: dict, part: str, key: str) -> str:
    return "n/a" if row.get(part) is None else _fmt(row[part].get(key))


def sensitivity_table(results: list[dict]) -> str:
    """Markdown: per method and T, how far the predictions move (and their L2) with each input withheld."""
    moved = " | ".join(f"{p}: moved (m) | {p}: L2 (m)" for p in WITHHELD_INPUTS)
    head = f"| Method | T | n | n (L2) | L2 (m) | {moved} |"
    rows = [head, "|---|---|---|---|---|" + "---|---|" * len(WITHHELD_INPUTS)]
    for r in results:
        section = r.get("sensitivity")
        if not section:
            continue
        for h, row in _by_horizon(section.get("horizons")):
            cells = [_fmt(row.get("n")), _fmt(row.get("n_L2")), _fmt(row.get("L2"))]
            cells += [_moved(row, p, k) for p in WITHHELD_INPUTS for k in ("displacement", "L2")]
            rows.append(f"| {r['policy']} | {h} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


SPREAD_NOTE = (
    "Standard deviation across the evaluated samples (with T real steps) of the predicted T-th waypoint "
    "beside the ground truth's, per axis and in total (sqrt(var_x + var_y)); ratio = predicted / truth. "
    "A method that writes one trajectory whatever it sees has spread 0."
)
SENSITIVITY_NOTE = (
    "Some of the evaluated samples (n, spread evenly) are predicted again with one input withheld: camera = "
    "every frame replaced by its own mean colour, history = the past waypoints set to zero (standing still), "
    "goal = the mean goal of those samples. moved = mean Euclidean distance (m) over the T points between "
    "the normal and the withheld prediction, over the n samples: 0 means the input is ignored. L2 = error "
    "against the truth over the n (L2) of them with T real steps, normally and withheld. n/a = the data has "
    "no such input."
)


def _sensitivity_notes(results: list[dict]) -> str:
    lines = []
    for r in results:
        section = r.get("sensitivity")
        if section:
            goal = ", ".join(f"{v:.2f}" for v in section["neutral"]["goal_value"])
            lines.append(f"- {r['policy']}: {section['samples']} samples, neutral goal ({goal}) m.")
        elif "sensitivity" in r:
            lines.append(f"- {r['policy']}: not measured (--sensitivity_samples=0).")
    return "\n".join(lines)


def statistics_note(results: list[dict]) -> str:
    """One line per method: what the intervals resample, and how many recordings there are."""
    lines = []
    for r in results:
        bootstrap = r.get("bootstrap")
        if not bootstrap or not bootstrap.get("resamples"):
            continue
        lines.append(
            f"- {r['policy']}: {bootstrap['level'] * 100:g} % intervals from {bootstrap['resamples']} "
            f"resamples of {r.get('n_recordings')} clusters ({bootstrap['cluster']}s; "
            f"{bootstrap['cluster_note']})."
        )
    return "\n".join(lines)


def difference_cells(d: dict) -> tuple[str, str]:
    """(difference, interval) cells of a paired difference (`PairedDifference.to_dict()`)."""
    ci = d["difference_ci"]
    interval = "-" if ci is None else f"[{ci[0]:+.3f}, {ci[1]:+.3f}]"
    difference = "-" if d["difference"] is None else f"{d['difference']:+.3f}"
    return difference, interval


def comparison_table(result: dict) -> str:
    """Markdown: the paired differences of `result` against the method in its `comparison`."""
    comparison = result["comparison"]
    a, b = result["policy"], comparison["against"]
    head = f"| T | metric | {a} - {b} | 95 % interval | n | recordings | verdict |"
    rows = [head, "|---|---|---|---|---|---|---|"]
    for h, metrics in sorted(comparison["horizons"].items(), key=lambda kv: int(kv[0])):
        for metric, d in metrics.items():
            difference, interval = difference_cells(d)
            rows.append(
                f"| {h} | {metric} | {difference} | {interval} | {d['n']} | {d['n_recordings']} | "
                f"{d['verdict']} |"
            )
    return "\n".join(rows)


def write_tables(results: list[dict], out: Path) -> None:
    """OUT/metrics.md (both tables, the spread and input sensitivity, any paired comparison) and
    OUT/metrics.csv (a row per method and T)."""
    datasets = sorted({r["dataset"] for r in results})
    text = f"# Open-loop evaluation\n\nTest data: {', '.join(datasets)}\n\n"
    text += paper_table(results) + "\n\n" + detail_table(results) + "\n"
    note = statistics_note(results)
    if note:
        text += (
            "\nMean ± half the width of the interval; the detailed table gives the interval.\n" + note + "\n"
        )
    if any(r.get("spread") for r in results):
        text += "\n## Prediction spread\n\n" + SPREAD_NOTE + "\n\n" + spread_table(results) + "\n"
    if any("sensitivity" in r for r in results):
        text += "\n## Input sensitivity\n\n" + SENSITIVITY_NOTE + "\n\n" + _sensitivity_notes(results) + "\n"
        if any(r.get("sensitivity") for r in results):
            text += "\n" + sensitivity_table(results) + "\n"
    for r in results:
        if r.get("comparison"):
            text += f"\n## Paired differences: {r['policy']} against {r['comparison']['against']}\n\n"
            text += "A method beats the other only where the interval excludes zero.\n\n"
            text += comparison_table(r) + "\n"
    (out / "metrics.md").write_text(text)
    intervals = [f"{c}_ci_{end}" for c in CI_COLUMNS for end in ("low", "high")]
    spread = [f"spread_{c}" for c in SPREAD_COLUMNS]
    sensitivity = [f"{p}_withheld_{k}" for p in WITHHELD_INPUTS for k in ("displacement", "L2")]
    with open(out / "metrics.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(
            [
                "policy",
                "dataset",
                "horizon",
                *COLUMNS,
                *intervals,
                "latency_p50_ms",
                "latency_p95_ms",
                *spread,
                *sensitivity,
            ]
        )
        for r in results:
            for h, row in sorted(r["horizons"].items(), key=lambda kv: int(kv[0])):
                bounds = [(row.get(f"{c}_ci") or [None, None])[k] for c in CI_COLUMNS for k in (0, 1)]
                spread_row = (r.get("spread") or {}).get(h) or {}
                moved = ((r.get("sensitivity") or {}).get("horizons") or {}).get(h) or {}
                withheld = [
                    (moved.get(p) or {}).get(k) for p in WITHHELD_INPUTS for k in ("displacement", "L2")
                ]
                writer.writerow(
                    [
                        r["policy"],
                        r["dataset"],
                        h,
                        *[row.get(c) for c in COLUMNS],
                        *bounds,
                        r["latency_ms"]["p50"],
                        r["latency_ms"]["p95"],
                        *[spread_row.get(c) for c in SPREAD_COLUMNS],
                        *withheld,
                    ]
                )
