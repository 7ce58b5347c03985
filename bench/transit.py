"""Transit modes and IK feasibility, measured side by side: generation rate, demos/min, time per transit,
simulated steps per kept demo with and without `datagen.feasibility`, and batched IK throughput.

    python -m bench.transit --attempts 30 --cases square:D0 square:D0_obstacle stack:D0 --out bench_transit.json

Attempts run in this process, one after another (`_run_attempt`, as a one-worker run does, without the files).
Each case runs linear with whole segments (MimicGen's default), then each of `--modes` with segments trimmed to
their skill part (`--skill-radius`): linear, plan, optimize (from linear) and optimize:plan (optimize from plan's
path and linear, `datagen.optimize_init=plan`); time per transit counts plan and optimize calls only.
`--trajopt-cases` times the optimiser before and after its rewrite on the same inputs: every optimisation of a few
optimize attempts, by the reference (mgtorch/datagen/trajopt_reference.py) and by trajopt.optimize.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

import mgtorch.datagen.generator as generator
from mgtorch.datagen.config import DatagenConfig, GenerateConfig
from mgtorch.datagen.feasibility import kinematics, solve_targets
from mgtorch.datagen.runner import _init_worker, _run_attempt
from mgtorch.datagen.trajopt_reference import ReferenceCost, reference_optimize
from mgtorch.envs.config import TaskConfig
from mgtorch.envs.registry import get_task


def run_case(task: str, variant: str, source: Path, attempts: int, **datagen: object) -> dict:
    cfg = GenerateConfig(task=TaskConfig(name=task, variant=variant), datagen=DatagenConfig(**datagen))
    _init_worker(cfg, str(source))
    times: list[float] = []
    inner = generator.transit

    def timed(env, c, T_start, T_to, held):  # type: ignore[no-untyped-def]
        t = time.perf_counter()
        try:
            return inner(env, c, T_start, T_to, held)
        finally:
            if c.transit != "linear":
                times.append(time.perf_counter() - t)

    generator.transit = timed
    ok, steps, aborted, t0 = 0, 0, {}, time.perf_counter()
    try:
        for a in tqdm(range(attempts), desc=f"{task} {variant} {datagen}", leave=False):
            r = _run_attempt(a)
            ok += r.success
            steps += r.num_steps
            if r.abort_reason:
                aborted[r.abort_reason] = aborted.get(r.abort_reason, 0) + 1
    finally:
        generator.transit = inner
    wall = time.perf_counter() - t0
    return {"task": task, "variant": variant, **datagen, "attempts": attempts, "success_rate": ok / attempts,
            "demos_per_min": ok / wall * 60, "s_per_attempt": wall / attempts, "aborted": aborted,
            "steps_per_kept_demo": steps / max(ok, 1),
            "transit_s_mean": float(np.mean(times)) if times else 0.0,
            "transit_s_p90": float(np.percentile(times, 90)) if times else 0.0, "transits": len(times)}


def mode_config(mode: str) -> dict[str, str]:
    """"optimize:plan" -> {transit: optimize, optimize_init: plan}; "plan" -> {transit: plan}."""
    transit, _, init = mode.partition(":")
    return {"transit": transit, **({"optimize_init": init} if init else {})}


def trajopt_speed(task: str, variant: str, source: Path, attempts: int, skill_radius: float) -> dict:
    """CPU seconds per optimisation, reference vs trajopt.optimize, on the optimisations of `attempts` optimize
    attempts (their costs and initialisations recorded as they ran), and the largest relative difference of the
    final costs."""
    import mgtorch.datagen.transit as transit_mod

    recorded, inner = [], transit_mod.optimize

    def record(cost, Q0):  # type: ignore[no-untyped-def]
        recorded.append((cost, Q0.clone()))
        return inner(cost, Q0)

    transit_mod.optimize = record
    try:
        run_case(task, variant, source, attempts, transit="optimize", skill_radius=skill_radius)
    finally:
        transit_mod.optimize = inner
    c0 = recorded[0][0]
    # torch.optim's first use in a process imports torch._dynamo (1-2 s): out of the timing
    reference_optimize(ReferenceCost(c0.kin, c0.q0, c0.T_goal, c0.boxes, c0.held, c0.margin), recorded[0][1], iters=1)
    t_ref = t_new = 0.0
    worst = 0.0
    for cost, Q0 in tqdm(recorded, desc=f"trajopt before/after {task} {variant}", leave=False):
        ref = ReferenceCost(cost.kin, cost.q0, cost.T_goal, cost.boxes, cost.held, cost.margin)
        t = time.process_time()
        _, c_ref = reference_optimize(ref, Q0)
        t_ref += time.process_time() - t
        t = time.process_time()
        _, c_new = inner(cost, Q0)
        t_new += time.process_time() - t
        worst = max(worst, float(((c_new - c_ref) / c_ref).abs().max()))
    n, N = len(recorded), [q.shape[1] for _, q in recorded]
    return {"task": task, "variant": variant, "optimisations": n, "waypoints": f"{min(N)}-{max(N)}",
            "reference_s": t_ref / n, "fast_s": t_new / n, "speedup": t_ref / t_new, "max_rel_cost_diff": worst}


def ik_throughput(source: Path, n: int = 1000) -> dict[str, float]:
    """Targets per second of the batched feasibility IK: on n reachable targets anywhere (FK of random joints,
    from mid-range joints), and on every target of a source file's demos, one demo (a batch) at a time from the
    arm's posture at its reset (the case generation meets)."""
    from mgtorch.datagen.source import load_source_demos
    from mgtorch.envs.base import ManipulationEnv

    env = ManipulationEnv(task="stack")
    kin = kinematics(str(env.task.xml_file))
    g = torch.Generator().manual_seed(0)
    q = kin.q_min + (kin.q_max - kin.q_min) * torch.rand(n, 7, generator=g, dtype=torch.float64)
    with torch.no_grad():
        T = kin(q)
    t = time.perf_counter()
    solve_targets(kin, T, 0.5 * (kin.q_min + kin.q_max))
    anywhere = n / (time.perf_counter() - t)
    env.reset(seed=0)
    demos = load_source_demos(source, env.task)
    t = time.perf_counter()
    for d in demos:
        solve_targets(kin, d.target_poses, env.data.qpos[env.arm_qpos])
    return {"random_targets_per_s": anywhere,
            "demo_targets_per_s": sum(len(d.target_poses) for d in demos) / (time.perf_counter() - t)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(prog="python -m bench.transit", description=__doc__.split("\n\n")[0])
    p.add_argument("--attempts", type=int, default=30)
    p.add_argument("--optimize-attempts", type=int, default=0, help="attempts of transit=optimize (0: --attempts)")
    p.add_argument("--cases", nargs="+", default=["square:D0", "square:D0_obstacle", "stack:D0"])
    p.add_argument("--modes", nargs="+", default=["linear", "plan", "optimize", "optimize:plan"])
    p.add_argument("--skill-radius", type=float, default=0.1)
    p.add_argument("--feasibility-cases", nargs="*", default=["square:D2", "stack:D1"])
    p.add_argument("--trajopt-cases", nargs="*", default=[], help="task:variant cases to time the optimiser on")
    p.add_argument("--trajopt-attempts", type=int, default=5)
    p.add_argument("--source-dir", type=Path, default=Path("data/source"))
    p.add_argument("--out", type=Path, default=None)
    a = p.parse_args(argv)
    torch.set_num_threads(1)
    rows = []
    cases = [c.split(":") for c in a.cases]
    for mode in a.modes:
        try:
            DatagenConfig(**mode_config(mode))
        except Exception as e:  # noqa: BLE001  (ConfigError; the message names the key)
            p.error(f"--modes {mode}: {e}")
    for task, variant in [*cases, *(c.split(":") for c in [*a.feasibility_cases, *a.trajopt_cases])]:
        get_task(task, variant)  # an unknown task or variant fails before anything runs
        if not (a.source_dir / f"{task}_D0_hold10.hdf5").exists():
            p.error(f"no source demos {a.source_dir / f'{task}_D0_hold10.hdf5'}; pass --source-dir")
    for task, variant in cases:
        src = a.source_dir / f"{task}_D0_hold10.hdf5"
        rows.append(run_case(task, variant, src, a.attempts, transit="linear"))
        for mode in a.modes:
            n = a.optimize_attempts if mode.startswith("optimize") and a.optimize_attempts else a.attempts
            rows.append(run_case(task, variant, src, n, **mode_config(mode), skill_radius=a.skill_radius))
        print(json.dumps(rows[-len(a.modes) - 1:], indent=1), file=sys.stderr)
    feas = []
    for task, variant in (c.split(":") for c in a.feasibility_cases):
        src = a.source_dir / f"{task}_D0_hold10.hdf5"
        for on in (False, True):
            feas.append(run_case(task, variant, src, a.attempts, feasibility=on))
    speed = [trajopt_speed(task, variant, a.source_dir / f"{task}_D0_hold10.hdf5", a.trajopt_attempts,
                           a.skill_radius) for task, variant in (c.split(":") for c in a.trajopt_cases)]
    ik = ik_throughput(a.source_dir / "stack_D0_hold10.hdf5")
    print("| task | variant | transit | skill_radius | attempts | success | demos/min | s/attempt | "
          "s/transit (mean, p90) | aborted |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        transit = r["transit"] + (f" ({r['optimize_init']})" if "optimize_init" in r else "")
        print(f"| {r['task']} | {r['variant']} | {transit} | {r.get('skill_radius', 0.0)} | {r['attempts']} | "
              f"{r['success_rate']:.0%} | {r['demos_per_min']:.1f} | {r['s_per_attempt']:.2f} | "
              f"{r['transit_s_mean']:.3f}, {r['transit_s_p90']:.3f} | {r['aborted'] or ''} |")
    print("\n| task | variant | feasibility | attempts | success | steps per kept demo | s/attempt | aborted |\n"
          "|---|---|---|---|---|---|---|---|")
    for r in feas:
        print(f"| {r['task']} | {r['variant']} | {r['feasibility']} | {r['attempts']} | {r['success_rate']:.0%} | "
              f"{r['steps_per_kept_demo']:.0f} | {r['s_per_attempt']:.2f} | {r['aborted'] or ''} |")
    if speed:
        print("\n| task | variant | optimisations | waypoints N | reference s | now s | speedup | "
              "max rel. cost diff |\n|---|---|---|---|---|---|---|---|")
    for r in speed:
        print(f"| {r['task']} | {r['variant']} | {r['optimisations']} | {r['waypoints']} | {r['reference_s']:.3f} | "
              f"{r['fast_s']:.3f} | {r['speedup']:.1f}x | {r['max_rel_cost_diff']:.1e} |")
    print(f"\nbatched IK (feasibility): {ik['random_targets_per_s']:.0f} targets/s on 1000 random reachable targets "
          f"from mid-range joints, {ik['demo_targets_per_s']:.0f} targets/s on Stack's source demos (a demo a batch)")
    if a.out:
        a.out.write_text(json.dumps({"transit": rows, "feasibility": feas, "trajopt": speed, "ik": ik}, indent=1))


if __name__ == "__main__":
    main()
