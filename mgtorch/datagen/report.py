"""Turn generation runs (their stats.json files) into a table (markdown + CSV) and a bar plot (PNG).

    python -m mgtorch.datagen.report data/generated --out data/reports/ablation

Each run is one row: task, variant, adaptation method, scene dynamics, attempts, successes, generation rate,
the subtask failures came from, and demos/min.
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

from mgtorch.errors import DatasetError

COLUMNS = ("task", "variant", "adapt", "perturb", "num_attempts", "num_success", "success_rate",
           "num_problematic", "subtask_failures", "demos_per_min")


def collect(roots: list[Path]) -> list[dict]:
    rows = []
    for root in roots:
        files = [root] if root.name == "stats.json" else sorted(root.rglob("stats.json"))
        for f in files:
            s = json.loads(f.read_text())
            row = {k: s.get(k, "") for k in COLUMNS}
            row["subtask_failures"] = ";".join(f"{k}={v}" for k, v in sorted(s.get("subtask_failures", {}).items()))
            row["path"] = str(f.parent)
            rows.append(row)
    if not rows:
        raise DatasetError(f"no stats.json under {[str(r) for r in roots]}; run `python generate.py` (or a "
                           f"`-m` sweep) first")
    return sorted(rows, key=lambda r: (r["task"], r["variant"], r["perturb"], r["adapt"]))


def markdown(rows: list[dict]) -> str:
    head = "| task | variant | perturb | adapt | attempts | successes | rate (%) | failures by subtask | demos/min |"
    lines = [head, "|" + " --- |" * 9]
    for r in rows:
        lines.append(f"| {r['task']} | {r['variant']} | {r['perturb']} | {r['adapt']} | {r['num_attempts']} | "
                     f"{r['num_success']} | {100 * float(r['success_rate']):.1f} | {r['subtask_failures'] or '-'} | "
                     f"{float(r['demos_per_min']):.0f} |")
    return "\n".join(lines) + "\n"


def bar_plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    groups = sorted({(r["task"], r["variant"], r["perturb"]) for r in rows})
    methods = sorted({r["adapt"] for r in rows})
    width = 0.8 / max(len(methods), 1)
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(groups)), 4))
    for j, m in enumerate(methods):
        xs, ys = [], []
        for i, g in enumerate(groups):
            hit = [r for r in rows if (r["task"], r["variant"], r["perturb"]) == g and r["adapt"] == m]
            if hit:
                xs.append(i + (j - (len(methods) - 1) / 2) * width)
                ys.append(100 * float(hit[0]["success_rate"]))
        bars = ax.bar(xs, ys, width, label=m)
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(range(len(groups)), [f"{t} {v}\n{p}" for t, v, p in groups])
    ax.set_ylabel("data generation rate (%)")
    ax.set_ylim(0, 105)
    ax.legend(title="adapt", loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title("Generation rate by adaptation method and scene dynamics")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_report(roots: list[Path], out: Path) -> tuple[Path, Path, Path]:
    rows = collect(roots)
    out.mkdir(parents=True, exist_ok=True)
    md, csv_path, png = out / "generation_rates.md", out / "generation_rates.csv", out / "generation_rates.png"
    md.write_text(markdown(rows))
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=[*COLUMNS, "path"])
        w.writeheader()
        w.writerows(rows)
    bar_plot(rows, png)
    return md, csv_path, png


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("roots", nargs="+", type=Path, help="run folders or folders to search for stats.json")
    p.add_argument("--out", type=Path, default=Path("data/reports/generation"))
    args = p.parse_args()
    from mgtorch.cli import run_cli

    paths = run_cli(lambda: write_report(args.roots, args.out))
    print(Path(paths[0]).read_text())
    print("\n".join(f"[mgtorch] wrote {x}" for x in paths))


if __name__ == "__main__":
    main()
