"""Turn generation runs (their stats.json files) into a table (markdown + CSV) and a bar plot (PNG).

    python -m mgtorch.datagen.report data/generated --out data/reports/ablation

Each run is one row: task, variant, adaptation method, scene dynamics, attempts, successes, generation rate,
the subtask failures came from, and demos/min. A run's setting is its `config.yaml` (written beside stats.json):
the adapter's and `datagen` fields and the source; where runs of one (task, variant, dynamics, method) differ in
it, a `setting` column names the fields that differ (a field a run lacks, because it predates it, shows as `-`).
The plot has one bar per (task, variant, dynamics, method, setting): runs of equal setting (e.g. a 100- and a
1000-attempt run) are pooled, successes over attempts.
"""

from __future__ import annotations

import math
from pathlib import Path

from mgtorch import reporting
from mgtorch.envs.registry import lookup_task
from mgtorch.errors import UnknownNameError
from mgtorch.reporting import differing_fields, find_json, grouped_bars, markdown_table, report_main, write_tables

COLUMNS = ("task", "variant", "adapt", "perturb", "setting", "num_attempts", "num_success", "success_rate",
           "num_problematic", "num_over_limits", "subtask_failures", "demos_per_min", "mimicgen_rate")
KEY = ("task", "variant", "perturb", "adapt")


def _setting(folder: Path) -> dict[str, str]:
    """What changes a run's generation rate, flattened: the adapter's and datagen fields and the source."""
    path = folder / "config.yaml"
    if not path.exists():
        return {}
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(OmegaConf.load(path))
    flat = {f"adapt.{k}": v for k, v in cfg.get("adapt", {}).items() if k != "name"}
    flat.update(cfg.get("datagen", {}))
    flat.update({k: cfg[k] for k in ("source", "num_source_demos") if k in cfg})
    return {k: reporting.setting_text(v) for k, v in flat.items()}


def _label_settings(rows: list[dict], settings: list[dict[str, str]]) -> None:
    """``row["setting"]``: the fields whose values differ among the runs sharing the row's KEY ('' if none)."""
    families: dict[tuple, list[dict[str, str]]] = {}
    for row, setting in zip(rows, settings, strict=True):
        families.setdefault(tuple(row[k] for k in KEY), []).append(setting)
    differs = {key: differing_fields(family, missing="-") for key, family in families.items()}
    for row, mine in zip(rows, settings, strict=True):
        row["setting"] = " ".join(f"{f}={mine.get(f, '-')}" for f in differs[tuple(row[k] for k in KEY)])


def _published_rate(row: dict) -> float | str:
    """MimicGen's rate (%) for the row's task and variant where it published one for this setting (its
    transform generation in a static scene), else ""."""
    if row["adapt"] != "transform" or row["perturb"] not in ("none", ""):
        return ""
    try:
        return lookup_task(str(row["task"])).mimicgen_rates.get(str(row["variant"]), "")
    except UnknownNameError:  # a run of a task this install does not have
        return ""


def collect(roots: list[Path]) -> list[dict]:
    rows, settings = [], []
    for folder, s in find_json(roots, "stats.json", "run `python generate.py` (or a `-m` sweep) first"):
        row = {k: s.get(k, "") for k in COLUMNS}
        row["mimicgen_rate"] = _published_rate(row)
        row["subtask_failures"] = ";".join(f"{k}={v}" for k, v in sorted(s.get("subtask_failures", {}).items()))
        row["path"] = str(folder)
        rows.append(row)
        settings.append(_setting(folder))
    _label_settings(rows, settings)
    return sorted(rows, key=lambda r: tuple(r[k] for k in (*KEY, "setting")))


def _series(row: dict) -> str:
    return f"{row['adapt']} {row['setting']}".strip()


def markdown(rows: list[dict]) -> str:
    columns = ("task", "variant", "perturb", "adapt", "setting", "attempts", "successes", "rate (%)",
               "over Franka's limits", "failures by subtask", "demos/min", "MimicGen (%)")
    cells = [(r["task"], r["variant"], r["perturb"], r["adapt"], r["setting"] or "-", r["num_attempts"],
              r["num_success"], f"{100 * float(r['success_rate']):.1f}",
              r["num_over_limits"] if r["num_over_limits"] != "" else "-", r["subtask_failures"] or "-",
              f"{float(r['demos_per_min']):.0f}", r["mimicgen_rate"] if r["mimicgen_rate"] != "" else "")
             for r in rows]
    return markdown_table(columns, cells) + "\n"


def pooled_rate(rows: list[dict], group: tuple, series: str) -> tuple[float, float] | None:
    """Generation rate (%) of every run of ``series`` (the method and its setting) in ``group`` (task, variant,
    perturb) pooled: all their successes over all their attempts, with its binomial standard error; None when
    there is no such run."""
    hit = [r for r in rows if (r["task"], r["variant"], r["perturb"]) == group and _series(r) == series]
    attempts = sum(int(r["num_attempts"]) for r in hit)
    if not attempts:
        return None
    rate = sum(int(r["num_success"]) for r in hit) / attempts
    return 100 * rate, 100 * math.sqrt(rate * (1 - rate) / attempts)


def bar_plot(rows: list[dict], path: Path) -> None:
    grouped_bars(path, sorted({(r["task"], r["variant"], r["perturb"]) for r in rows}),
                 sorted({_series(r) for r in rows}), lambda g, m: pooled_rate(rows, g, m),
                 lambda g: f"{g[0]} {g[1]}\n{g[2]}", "data generation rate (%, ± binomial s.e.)", "adapt",
                 "Generation rate by adaptation method and scene dynamics")


def write_report(roots: list[Path], out: Path) -> tuple[Path, Path, Path]:
    rows = collect(roots)
    md, csv_path = write_tables(out, "generation_rates", markdown(rows), rows, [*COLUMNS, "path"])
    png = out / "generation_rates.png"
    bar_plot(rows, png)
    return md, csv_path, png


if __name__ == "__main__":
    report_main(__doc__, "stats.json", "data/reports/generation", write_report)
