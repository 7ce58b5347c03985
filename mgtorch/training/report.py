"""Turn training runs (their summary.json files) into a seed-aggregated table (markdown + CSV) and a bar plot (PNG).

    python train.py -m seed=0,1,2 policy=bc,bc_rnn ...
    python -m mgtorch.training.report data/runs --out data/reports/training

Runs are grouped by (task, variant, policy, adapt); each group is one row with the number of seeds and the
mean and sample standard deviation (ddof=1; empty for a single seed) of the final and the best success rate.
The plot shows the best success rate (the maximum over a run's evaluations, as MimicGen reports it).
"""

from __future__ import annotations

import statistics
from pathlib import Path

from mgtorch.reporting import find_json, grouped_bars, markdown_table, report_main, write_tables

KEYS = ("task", "variant", "policy", "adapt")
COLUMNS = (*KEYS, "n_seeds", "seeds", "steps", "eval_episodes", "success_mean", "success_std",
           "best_success_mean", "best_success_std", "wall_time_s_mean")


def collect(roots: list[Path]) -> list[dict]:
    """Every summary.json under ``roots`` (a root may also be a summary.json itself), one dict each."""
    found = find_json(roots, "summary.json", "run `python train.py` (or a `-m seed=0,1,2` sweep) first")
    return [{**s, "path": str(folder)} for folder, s in found]


def _mean_std(values: list[float | None]) -> tuple[float | str, float | str]:
    """Mean and sample std of the values that are not None; "" where undefined."""
    xs = [float(v) for v in values if v is not None]
    if not xs:
        return "", ""
    return statistics.fmean(xs), statistics.stdev(xs) if len(xs) > 1 else ""


def aggregate(runs: list[dict]) -> list[dict]:
    """One row per (task, variant, policy, adapt), sorted by those keys."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        groups.setdefault(tuple(str(r.get(k) or "") for k in KEYS), []).append(r)
    rows = []
    for key, members in sorted(groups.items()):
        members.sort(key=lambda r: r.get("seed", 0))
        success = _mean_std([r.get("success_rate") for r in members])
        best = _mean_std([r.get("best_success_rate") for r in members])
        rows.append({
            **dict(zip(KEYS, key, strict=True)), "n_seeds": len(members),
            "seeds": ";".join(str(r.get("seed", "")) for r in members),
            "steps": ";".join(sorted({str(r.get("steps", "")) for r in members})),
            "eval_episodes": ";".join(sorted({str(r.get("eval_episodes", "")) for r in members})),
            "success_mean": success[0], "success_std": success[1],
            "best_success_mean": best[0], "best_success_std": best[1],
            "wall_time_s_mean": _mean_std([r.get("wall_time_s") for r in members])[0],
        })
    return rows


def _pct(mean: float | str, std: float | str) -> str:
    if mean == "":
        return "-"
    return f"{100 * float(mean):.1f}" + (f" ± {100 * float(std):.1f}" if std != "" else "")


def markdown(rows: list[dict]) -> str:
    columns = ("task", "variant", "adapt", "policy", "seeds", "steps", "episodes", "final success (%)",
               "best success (%)", "wall time (s)")
    cells = [(r["task"], r["variant"], r["adapt"] or "-", r["policy"], r["n_seeds"], r["steps"], r["eval_episodes"],
              _pct(r["success_mean"], r["success_std"]), _pct(r["best_success_mean"], r["best_success_std"]),
              f"{float(r['wall_time_s_mean']):.1f}" if r["wall_time_s_mean"] != "" else "-") for r in rows]
    return markdown_table(columns, cells) + "\n\nmean ± sample standard deviation over seeds\n"


def bar_plot(rows: list[dict], path: Path) -> None:
    def best(group: tuple, policy: str) -> tuple[float, float] | None:
        hit = [r for r in rows if (r["task"], r["variant"], r["adapt"]) == group and r["policy"] == policy]
        if not hit or hit[0]["best_success_mean"] == "":
            return None
        std = hit[0]["best_success_std"]
        return 100 * float(hit[0]["best_success_mean"]), 100 * float(std) if std != "" else 0.0

    grouped_bars(path, sorted({(r["task"], r["variant"], r["adapt"]) for r in rows}),
                 sorted({r["policy"] for r in rows}), best, lambda g: f"{g[0]} {g[1]}\n{g[2] or '-'}",
                 "best success rate (%)", "policy", "Policy success rate by dataset (mean ± sample std over seeds)")


def write_report(roots: list[Path], out: Path) -> tuple[Path, Path, Path]:
    rows = aggregate(collect(roots))
    md, csv_path = write_tables(out, "success_rates", markdown(rows), rows, COLUMNS)
    png = out / "success_rates.png"
    bar_plot(rows, png)
    return md, csv_path, png


if __name__ == "__main__":
    report_main(__doc__, "summary.json", "data/reports/training", write_report)
