"""What the generation and training reports share: finding the per-run JSON files, formatting and writing the
markdown and CSV tables, a grouped bar plot, and the command line (`python -m mgtorch.<x>.report ROOTS --out DIR`)."""

from __future__ import annotations

import argparse
import csv
import json
from collections.abc import Callable, Sequence
from pathlib import Path

from mgtorch.errors import DatasetError


def find_json(roots: list[Path], name: str, hint: str) -> list[tuple[Path, dict]]:
    """(folder, parsed file) for every `name` under `roots` (a root may be such a file itself)."""
    found = []
    for root in roots:
        for f in [root] if root.name == name else sorted(root.rglob(name)):
            found.append((f.parent, json.loads(f.read_text())))
    if not found:
        raise DatasetError(f"no {name} under {[str(r) for r in roots]}; {hint}")
    return found


def setting_text(value: object) -> str:
    """A setting's value as a report prints it, in the spelling a Hydra override takes: ``true``/``false``,
    ``null``, a sequence comma-joined (``256,512,1024``)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if value is None:
        return "null"
    if isinstance(value, list | tuple):
        return ",".join(setting_text(v) for v in value)
    return str(value)


def differing_fields(settings: list[dict[str, str]], missing: str | None = None) -> list[str]:
    """The fields whose values differ among ``settings``, sorted. A field some settings lack is skipped when
    ``missing`` is None (it is unknown there), else it counts as the value ``missing`` there."""
    if missing is None:
        fields = set.intersection(*(set(s) for s in settings)) if settings else set()
    else:
        fields = {f for s in settings for f in s}
    return [f for f in sorted(fields) if len({s.get(f, missing) for s in settings}) > 1]


def markdown_table(columns: Sequence[str], rows: Sequence[Sequence[object]]) -> str:
    """A markdown table: the header row, the separator, one line per row of cells (no trailing newline)."""
    lines = ["| " + " | ".join(columns) + " |", "|" + " --- |" * len(columns)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def write_tables(out: Path, stem: str, text: str, rows: list[dict], columns: Sequence[str]) -> tuple[Path, Path]:
    """`<out>/<stem>.md` (the given markdown) and `<out>/<stem>.csv` (rows over columns)."""
    out.mkdir(parents=True, exist_ok=True)
    md, csv_path = out / f"{stem}.md", out / f"{stem}.csv"
    md.write_text(text)
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    return md, csv_path


def grouped_bars(path: Path, groups: list[tuple], series: list[str],
                 value: Callable[[tuple, str], tuple[float, float] | None], group_label: Callable[[tuple], str],
                 ylabel: str, legend: str, title: str) -> None:
    """One cluster of bars per group, one bar per series; value(group, series) -> (percent, error) or None."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width = 0.8 / max(len(series), 1)
    legend_width = 0.3 + 0.075 * max((len(s) for s in series), default=0)  # inches, for the legend at the right
    fig, ax = plt.subplots(figsize=(max(6, 1.6 * len(groups)) + legend_width, 4))
    palette = plt.get_cmap("tab10" if len(series) <= 10 else "tab20").colors  # no two series share a colour up to 20
    for j, s in enumerate(series):
        xs, ys, errs = [], [], []
        for i, g in enumerate(groups):
            v = value(g, s)
            if v is not None:
                xs.append(i + (j - (len(series) - 1) / 2) * width)
                ys.append(v[0])
                errs.append(v[1])
        errs = [e if e > 0 else float("nan") for e in errs]  # NaN: no error bar (a single seed has no spread)
        bars = ax.bar(xs, ys, width, yerr=errs, capsize=3, label=s, color=palette[j % len(palette)])
        ax.bar_label(bars, fmt="%.0f", fontsize=7)
    ax.set_xticks(range(len(groups)), [group_label(g) for g in groups])
    ax.set_ylabel(ylabel)
    ax.set_ylim(0, 105)
    ax.legend(title=legend, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def report_main(doc: str, what: str, default_out: str, write: Callable[[list[Path], Path], tuple]) -> None:
    """The report command: ROOTS... [--out DIR]; prints the markdown table and the files written."""
    p = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("roots", nargs="+", type=Path, help=f"run folders or folders to search for {what}")
    p.add_argument("--out", type=Path, default=Path(default_out))
    args = p.parse_args()
    from mgtorch.cli import run_cli

    paths = run_cli(lambda: write(args.roots, args.out))
    print(Path(paths[0]).read_text())
    print("\n".join(f"[mgtorch] wrote {x}" for x in paths))
