"""Turn training runs (their summary.json files) into a seed-aggregated table (markdown + CSV) and a bar plot (PNG).

    python train.py -m seed=0,1,2 policy=bc,bc_rnn ...
    python -m mgtorch.training.report data/runs --out data/reports/training

Runs are grouped by (task, variant, policy, adapt) and by their whole setting: the dataset (its folder), steps,
batch size, precision and the resolved policy config (summary.json's ``policy_config``), so that only the seed
varies within a row. Where one (task, variant, policy, adapt) has rows of different settings, the ``setting``
column names what differs (``down_dims=256,512,1024``, ``precision=bf16``, ``data=stack_D0_transform_1000``, ...).
Each row has the number of seeds and the mean and sample standard deviation (ddof=1; empty for a single seed) of
the final and the best success rate. The plot shows the best success rate (the maximum over a run's evaluations,
as MimicGen reports it).
"""

from __future__ import annotations

import dataclasses
import json
import statistics
from pathlib import Path

from mgtorch import reporting
from mgtorch.errors import ConfigError
from mgtorch.reporting import differing_fields, find_json, grouped_bars, markdown_table, report_main, write_tables
from models.registry import get_spec

KEYS = ("task", "variant", "policy", "adapt")
SETTING = ("data", "steps", "batch_size", "precision")  # with the policy config: equal within a row
COLUMNS = (*KEYS, "setting", "n_seeds", "seeds", *SETTING, "eval_episodes", "success_mean", "success_std",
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


def _field_defaults(policy: str) -> dict[str, object]:
    """The policy config's field defaults ({} for a policy this checkout does not register)."""
    try:
        config_cls = get_spec(policy).config_cls
    except ConfigError:
        return {}
    return {f.name: f.default for f in dataclasses.fields(config_cls) if f.default is not dataclasses.MISSING}


def _setting(run: dict) -> dict[str, str]:
    """The run's setting as strings: steps, batch size, precision and every policy config field. A field that a
    summary written before the field existed lacks takes the field's default (what that run trained with), so
    such a run groups with newer runs of the same setting."""
    recorded = run.get("policy_config") or {}
    config = {**_field_defaults(str(run.get("policy", ""))), **recorded} if recorded else {}
    data = Path(str(run.get("data", "")))
    setting = {k: reporting.setting_text(run.get(k, "")) for k in SETTING}
    setting["data"] = data.parent.name if data.name == "demo.hdf5" else data.name  # the dataset's folder
    return {**setting, **{k: reporting.setting_text(v) for k, v in sorted(config.items())}}


def _differences(settings: list[dict[str, str]]) -> list[str]:
    """The fields (other than steps and batch size, which have columns) whose values differ among ``settings``;
    a field some runs lack (summaries written before ``policy_config`` was recorded) is not a difference."""
    return [k for k in differing_fields(settings) if k not in ("steps", "batch_size")]


def aggregate(runs: list[dict]) -> list[dict]:
    """One row per (task, variant, policy, adapt) and setting, sorted by those keys."""
    groups: dict[tuple, list[dict]] = {}
    for r in runs:
        key = (*(str(r.get(k) or "") for k in KEYS), json.dumps(_setting(r), sort_keys=True))
        groups.setdefault(key, []).append(r)
    families: dict[tuple, list[dict[str, str]]] = {}
    for key in groups:
        families.setdefault(key[: len(KEYS)], []).append(json.loads(key[-1]))
    rows = []
    for key, members in sorted(groups.items()):
        members.sort(key=lambda r: r.get("seed", 0))
        setting = json.loads(key[-1])
        differs = _differences(families[key[: len(KEYS)]])
        success = _mean_std([r.get("success_rate") for r in members])
        best = _mean_std([r.get("best_success_rate") for r in members])
        rows.append({
            **dict(zip(KEYS, key[: len(KEYS)], strict=True)),
            "setting": " ".join(f"{k}={setting.get(k, '')}" for k in differs),
            "n_seeds": len(members), "seeds": ";".join(str(r.get("seed", "")) for r in members),
            **{k: setting[k] for k in SETTING},
            "eval_episodes": ";".join(sorted({str(r.get("eval_episodes", "")) for r in members})),
            "success_mean": success[0], "success_std": success[1],
            "best_success_mean": best[0], "best_success_std": best[1],
            "wall_time_s_mean": _mean_std([r.get("wall_time_s") for r in members])[0],
        })
    rows.sort(key=lambda r: (*(r[k] for k in KEYS), _int(r["steps"]), r["setting"]))
    return rows


def _int(text: str) -> int:
    return int(text) if text.isdigit() else -1


def _pct(mean: float | str, std: float | str) -> str:
    if mean == "":
        return "-"
    return f"{100 * float(mean):.1f}" + (f" ± {100 * float(std):.1f}" if std != "" else "")


def markdown(rows: list[dict]) -> str:
    """The table; the ``setting`` column only where some row has one."""
    with_setting = any(r["setting"] for r in rows)
    columns = ("task", "variant", "adapt", "policy", *(("setting",) if with_setting else ()), "seeds", "steps",
               "batch", "episodes", "final success (%)", "best success (%)", "wall time (s)")
    cells = [(r["task"], r["variant"], r["adapt"] or "-", r["policy"], *((r["setting"] or "-",) if with_setting
              else ()), r["n_seeds"], r["steps"], r["batch_size"] or "-", r["eval_episodes"],
              _pct(r["success_mean"], r["success_std"]), _pct(r["best_success_mean"], r["best_success_std"]),
              f"{float(r['wall_time_s_mean']):.1f}" if r["wall_time_s_mean"] != "" else "-") for r in rows]
    return markdown_table(columns, cells) + "\n\nmean ± sample standard deviation over seeds\n"


def _series(row: dict, rows: list[dict]) -> str:
    """The plot's bar label: the policy, plus its setting and steps where those tell its bars apart."""
    family = [r for r in rows if all(r[k] == row[k] for k in KEYS)]
    parts = [row["setting"]] if row["setting"] else []
    if len({r["steps"] for r in family}) > 1:
        parts.append(f"{row['steps']} steps")
    return row["policy"] + (f" ({', '.join(parts)})" if parts else "")


def bar_plot(rows: list[dict], path: Path) -> None:
    labels = [_series(r, rows) for r in rows]

    def best(group: tuple, series: str) -> tuple[float, float] | None:
        hit = [r for r, label in zip(rows, labels, strict=True)
               if (r["task"], r["variant"], r["adapt"]) == group and label == series]
        if not hit or hit[0]["best_success_mean"] == "":
            return None
        std = hit[0]["best_success_std"]
        return 100 * float(hit[0]["best_success_mean"]), 100 * float(std) if std != "" else 0.0

    grouped_bars(path, sorted({(r["task"], r["variant"], r["adapt"]) for r in rows}),
                 list(dict.fromkeys(sorted(labels))), best, lambda g: f"{g[0]} {g[1]}\n{g[2] or '-'}",
                 "best success rate (%)", "policy", "Policy success rate by dataset (mean ± sample std over seeds)")


def write_report(roots: list[Path], out: Path) -> tuple[Path, Path, Path]:
    rows = aggregate(collect(roots))
    md, csv_path = write_tables(out, "success_rates", markdown(rows), rows, COLUMNS)
    png = out / "success_rates.png"
    bar_plot(rows, png)
    return md, csv_path, png


if __name__ == "__main__":
    report_main(__doc__, "summary.json", "data/reports/training", write_report)
