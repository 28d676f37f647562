"""Tables laid out like the paper's (Tables 1-3): methods as rows, L2 / L1 per horizon."""

import csv
from pathlib import Path

COLUMNS = ("L2", "L1", "FDE", "IEAcc", "TPR", "L2@S", "L1@S", "n")


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, int):
        return str(value)
    return f"{value:.{digits}f}"


def paper_table(results: list[dict]) -> str:
    """Markdown: | Method | T=5 L2 | T=5 L1 | ... | (the layout of the paper's Table 1)."""
    horizons = sorted({int(h) for r in results for h in r["horizons"]})
    head = "| Method | " + " | ".join(f"T={h} L2 (m) | T={h} L1 (m)" for h in horizons) + " |"
    rule = "|---|" + "---|---|" * len(horizons)
    rows = []
    for r in results:
        cells = []
        for h in horizons:
            row = r["horizons"].get(str(h), {})
            cells += [_fmt(row.get("L2")), _fmt(row.get("L1"))]
        rows.append(f"| {r['policy']} | " + " | ".join(cells) + " |")
    return "\n".join([head, rule, *rows])


def detail_table(results: list[dict]) -> str:
    """Markdown: every metric per method and horizon, with latency."""
    head = "| Method | T | " + " | ".join(COLUMNS) + " | latency p50 (ms) | latency p95 (ms) |"
    rule = "|---|---|" + "---|" * (len(COLUMNS) + 2)
    rows = []
    for r in results:
        for h, row in sorted(r["horizons"].items(), key=lambda kv: int(kv[0])):
            cells = [_fmt(row.get(c)) for c in COLUMNS]
            latency = [_fmt(r["latency_ms"]["p50"], 1), _fmt(r["latency_ms"]["p95"], 1)]
            rows.append(f"| {r['policy']} | {h} | " + " | ".join(cells + latency) + " |")
    return "\n".join([head, rule, *rows])


def write_tables(results: list[dict], out: Path) -> None:
    """OUT/metrics.md (both tables) and OUT/metrics.csv (one row per method and horizon)."""
    datasets = sorted({r["dataset"] for r in results})
    text = f"# Open-loop evaluation\n\nTest data: {', '.join(datasets)}\n\n"
    text += paper_table(results) + "\n\n" + detail_table(results) + "\n"
    (out / "metrics.md").write_text(text)
    with open(out / "metrics.csv", "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["policy", "dataset", "horizon", *COLUMNS, "latency_p50_ms", "latency_p95_ms"])
        for r in results:
            for h, row in sorted(r["horizons"].items(), key=lambda kv: int(kv[0])):
                writer.writerow(
                    [
                        r["policy"],
                        r["dataset"],
                        h,
                        *[row.get(c) for c in COLUMNS],
                        r["latency_ms"]["p50"],
                        r["latency_ms"]["p95"],
                    ]
                )
