"""Generation throughput: successful demos per minute on a task's D0 (Stack by default), and the pipeline's share
of raw physics.

    .venv/bin/python bench/generate.py [--task stack] [--num-demos 300] [--workers 1 2] [--num-source-demos 10]
                                       [--repeats 2] [--sections workers share]

Any task generation runs, single-arm or two-arm (`--task two_arm_lift_tray`: its two-arm demonstrator records the
sources, and the raw physics below is the two-arm scene's).

One source file is recorded once (scripted demonstrator, D0) and every run then does the same job
(`run_generation`, transform adapter, default DatagenConfig, low-dim observations, seed 0) into a fresh out
folder. Because attempt a always uses the streams of (seed, a), every run writes the same demos, so the runs do
the same work and their ratios are pure speed-ups. The host is a shared VM whose speed drifts by 10-20% over a
minute, so the runs go in interleaved rounds (`--repeats`) and each setting keeps its fastest round.

workers: demos/min with each worker count (physical validity on, the default). The clock runs around the whole
`run_generation` call, so it includes loading the sources, the worker pool's start-up (forkserver: each worker
imports torch and builds its own MuJoCo env) and writing the files; the runner's own `wall_time_s` (from just before
the pool starts) is printed beside it, and so is its `pool_start_s` (the forkserver's start, which imports torch
once: a fixed cost of about a second that short runs feel), with the rate it would give without it.

share: one worker, physical validity off and on. The raw-physics ceiling per core is the demos/min a pipeline
would reach if it cost nothing but MuJoCo's physics: raw mj_step/s of the task's resting scene in this process
(measured right before and after the run, averaged) divided by the physics steps a kept demo needs (every
attempt's control steps x n_substeps plus each reset's settling steps, over the kept demos: the success rate is
included). The share is the pipeline's demos/min over that ceiling. Physics in an attempt (contacts, a grasped
cube) costs more per step than the resting scene, so a second ceiling times mj_step from the stored states of
the kept demos themselves (`--state-demos` of them, once a round, the fastest): the share of that one is what the
Python around MuJoCo leaves. Validity's cost is the ratio of the two runs' times.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import mujoco

# only what every version of mgtorch has: `--one-run` also runs under a baseline checkout (`--baseline`)
from mgtorch.data.robomimic_io import list_demos, read_episode
from mgtorch.datagen.config import GenerateConfig, TaskConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.envs.base import STATE_SPEC, ManipulationEnv

REPO = Path(__file__).resolve().parents[1]


def _env(task: str) -> ManipulationEnv:
    """The task's D0 environment: the two-arm scene (BimanualEnv) for a two-arm task."""
    try:
        from mgtorch.envs.bimanual.registry import is_bimanual
    except ImportError:  # a baseline checkout from before the two-arm tasks
        return ManipulationEnv(task=task, variant="D0")
    if not is_bimanual(task):
        return ManipulationEnv(task=task, variant="D0")
    from mgtorch.envs.bimanual.env import BimanualEnv

    return BimanualEnv(task=task, variant="D0")


def _physics_rate(steps: int, clock=time.perf_counter, task: str = "stack") -> float:
    """Raw mj_step/s of the task's resting D0 scene in this process (no controller, no pipeline), timed by `clock`."""
    env = _env(task)
    env.reset(seed=0)
    t0 = clock()
    for _ in range(steps):
        mujoco.mj_step(env.model, env.data)
    return steps / (clock() - t0)


def _demo_state_rate(path: Path, num_demos: int, clock=time.process_time, task: str = "stack") -> float:
    """Raw mj_step/s from the stored states of the first `num_demos` demos of a file: n_substeps steps from each
    control step's start state (with the controller's last command in it), on a fresh MjData, timed by `clock`."""
    env = _env(task)
    m, d, n = env.model, mujoco.MjData(env.model), env.n_substeps
    elapsed, steps = 0.0, 0
    for name in list_demos(path)[:num_demos]:
        for state in read_episode(path, name).states:
            mujoco.mj_setState(m, d, state, STATE_SPEC)
            mujoco.mj_forward(m, d)
            t0 = clock()
            mujoco.mj_step(m, d, nstep=n)
            elapsed += clock() - t0
            steps += n
    return steps / elapsed


def physics_ceiling(workers: int, steps: int = 100_000, task: str = "stack") -> float:
    """How much faster `workers` processes step raw physics than one, on this host right now: the most any
    pipeline can scale by. (A VM's vCPUs are not always independent: this has read from 1.5x to 2.0x here.)"""
    one = _physics_rate(steps, task=task)
    with mp.get_context("fork").Pool(workers) as pool:  # fork is safe here: this process has run no torch op
        many = sum(pool.starmap(_physics_rate, [(steps, time.perf_counter, task)] * workers))
    return many / one


def _config(args: argparse.Namespace, source: Path, out: Path, workers: int, validity: bool = True
            ) -> GenerateConfig:
    return GenerateConfig(task=TaskConfig(name=args.task, variant="D0"), source=str(source), out=str(out),
                          num_demos=args.num_demos, workers=workers, seed=args.seed, progress=False,
                          physical_validity=validity)


def workers_section(args: argparse.Namespace, source: Path, tmp: Path) -> None:
    header = (f"{'workers':>7} {'demos':>5} {'attempts':>8} {'success':>7} {'wall s':>7} {'runner s':>8} "
              f"{'demos/min':>9} {'attempts/s':>10} {'pool start s':>12} {'demos/min w/o start':>19}")
    print(header)
    print("-" * len(header))
    rows: dict[int, dict] = {}
    ceilings = []
    for rnd in range(args.repeats):  # interleaved rounds, so a slow spell of the host hits every count alike
        ceilings.append(physics_ceiling(max(args.workers), task=args.task))
        for w in args.workers:
            t0 = time.perf_counter()
            stats = run_generation(_config(args, source, tmp / f"workers{w}_round{rnd}", w))
            wall = time.perf_counter() - t0
            row = {**stats, "wall": wall, "demos_per_min": stats["num_success"] / wall * 60,
                   "attempts_per_s": stats["num_attempts"] / wall, "startup": stats["pool_start_s"]}
            row["steady_demos_per_min"] = stats["num_success"] / max(wall - row["startup"], 1e-9) * 60
            if w not in rows or wall < rows[w]["wall"]:
                rows[w] = row
            print(f"{w:>7} {row['num_success']:>5} {row['num_attempts']:>8} {row['success_rate']:>7.1%} "
                  f"{wall:>7.1f} {row['wall_time_s']:>8.1f} {row['demos_per_min']:>9.1f} "
                  f"{row['attempts_per_s']:>10.2f} {row['startup']:>12.1f} {row['steady_demos_per_min']:>19.1f}")

    base = rows[args.workers[0]]
    print(f"\nfastest of {args.repeats} rounds per worker count:")
    for w in args.workers[1:]:
        print(f"ratio {w}w/{args.workers[0]}w demos/min: {rows[w]['demos_per_min'] / base['demos_per_min']:.2f}x "
              f"(attempts/s {rows[w]['attempts_per_s'] / base['attempts_per_s']:.2f}x); without the pool start-up "
              f"(runner's pool_start_s): {rows[w]['steady_demos_per_min'] / base['steady_demos_per_min']:.2f}x")
    ceiling = max(ceilings)
    top = max(args.workers)
    print(f"raw physics ceiling ({top} processes stepping MuJoCo vs 1), per round: "
          f"{', '.join(f'{c:.2f}x' for c in ceilings)}; pipeline scaling efficiency {top}w: "
          f"{rows[top]['demos_per_min'] / base['demos_per_min'] / ceiling:.0%} of the best ceiling")
    same = len({(r["num_success"], r["num_attempts"]) for r in rows.values()}) == 1
    summary = ", ".join(f"{w}w {r['demos_per_min']:.0f} demos/min" for w, r in rows.items())
    print(f"summary: {args.task} D0 generation {summary}; success rate {base['success_rate']:.1%} over "
          f"{base['num_attempts']} attempts; runs {'identical' if same else 'DIFFER'} in work done; "
          f"pool start-up included")


def one_run(spec: dict) -> dict:
    """One 1-worker generation run in this process between two raw-physics measurements (`--one-run SPEC`)."""
    task = spec.get("task", "stack")
    rates = [_physics_rate(spec["physics_steps"] // 2, task=task),
             _physics_rate(spec["physics_steps"] // 2, time.process_time, task)]
    cfg = GenerateConfig(task=TaskConfig(name=task, variant="D0"), source=spec["source"], out=spec["out"],
                         num_demos=spec["num_demos"], workers=1, seed=spec["seed"], progress=False,
                         physical_validity=spec["validity"])
    t0, c0 = time.perf_counter(), time.process_time()
    stats = run_generation(cfg)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0  # one process: its CPU time is the job's
    rates += [_physics_rate(spec["physics_steps"] // 2, task=task),
              _physics_rate(spec["physics_steps"] // 2, time.process_time, task)]
    keys = ("num_success", "num_attempts", "success_rate", "num_control_steps")
    return {"wall": wall, "cpu": cpu, "rate": max(rates[0::2]), "rate_cpu": max(rates[1::2]),
            **{k: stats.get(k) for k in keys}}


def _run_in(code: Path, spec: dict) -> dict:
    """`one_run(spec)` in a fresh interpreter that imports mgtorch from the checkout `code`."""
    env = {**os.environ, "PYTHONPATH": str(code)}
    proc = subprocess.run([sys.executable, str(Path(__file__).resolve()), "--one-run", json.dumps(spec)],
                          env=env, cwd=code, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"the run in {code} failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def share_section(args: argparse.Namespace, source: Path, tmp: Path) -> None:
    from mgtorch.envs.base import SETTLE_STEPS  # this checkout's

    n_substeps = _env(args.task).n_substeps
    codes = {"this": REPO} | ({"baseline": args.baseline.resolve()} if args.baseline else {})
    header = (f"{'code':>8} {'validity':>8} {'demos':>5} {'attempts':>8} {'wall s':>7} {'cpu s':>6} "
              f"{'demos/min':>9} {'mj_step/s':>9} {'cpu':>7}")
    print(header)
    print("-" * len(header))
    rows: dict[tuple[str, bool], dict] = {}
    rates, rates_cpu, state_rates, work = [], [], [], set()
    for rnd in range(args.repeats):  # interleaved, so a slow spell of the host hits every setting alike
        for validity in (False, True):
            for code, path in codes.items():
                out = tmp / f"share_{code}_validity{int(validity)}_round{rnd}"
                r = _run_in(path, {"source": str(source), "out": str(out), "num_demos": args.num_demos,
                                   "seed": args.seed, "validity": validity, "physics_steps": args.physics_steps,
                                   "task": args.task})
                r["out"] = out
                rates.append(r["rate"])
                rates_cpu.append(r["rate_cpu"])
                work.add((r["num_success"], r["num_attempts"]))
                if code == "this":  # the same work for every code and setting (checked below)
                    physics = r["num_control_steps"] * n_substeps + r["num_attempts"] * SETTLE_STEPS
                best = rows.get((code, validity))
                rows[code, validity] = r if best is None or r["wall"] < best["wall"] else best
                rows[code, validity]["cpu"] = min(r["cpu"], (best or r)["cpu"])
                print(f"{code:>8} {'on' if validity else 'off':>8} {r['num_success']:>5} {r['num_attempts']:>8} "
                      f"{r['wall']:>7.1f} {r['cpu']:>6.1f} {r['num_success'] / r['wall'] * 60:>9.1f} "
                      f"{r['rate']:>9.0f} {r['rate_cpu']:>7.0f}")
        # the kept demos' own physics, once a round like the resting scene's (the host's speed drifts): the fastest
        state_rates.append(_demo_state_rate(tmp / f"share_this_validity0_round{rnd}" / "demo.hdf5", args.state_demos,
                                            task=args.task))
    # the ceiling: the fastest raw physics measured in the section (so no slow spell inflates a share), over the
    # physics steps a kept demo needs; each setting keeps its fastest run
    n = rows["this", False]["num_success"]
    per_demo = physics / n
    ceiling, ceiling_cpu = max(rates) * 60 / per_demo, max(rates_cpu) * 60 / per_demo  # demos/min of physics alone
    state_rate = max(state_rates)  # CPU time
    print(f"\nphysics steps per kept demo {per_demo:.0f} (all attempts' control steps x {n_substeps} + "
          f"{SETTLE_STEPS} per reset; success rate {rows['this', False]['success_rate']:.1%}); fastest raw mj_step/s "
          f"of the resting scene {max(rates):.0f} (CPU time {max(rates_cpu):.0f}): ceiling {ceiling:.0f} demos/min "
          f"per core ({ceiling_cpu:.0f}); raw mj_step/s (CPU time) from the states of {args.state_demos} kept demos, "
          f"fastest of {args.repeats} rounds, {state_rate:.0f}, {state_rate / max(rates_cpu):.2f}x the resting "
          f"scene's")
    shares = {}
    for code in codes:
        for validity in (False, True):
            r = rows[code, validity]
            share, share_cpu = n / r["wall"] * 60 / ceiling, n / r["cpu"] * 60 / ceiling_cpu
            shares[code, validity] = share, share_cpu
            print(f"{code:>8} validity {'on ' if validity else 'off'}: {n / r['wall'] * 60:6.1f} demos/min, share of "
                  f"the raw-physics ceiling per core {share:.1%} (CPU time: {share_cpu:.1%}; against the kept "
                  f"demos' own physics {share_cpu * max(rates_cpu) / state_rate:.1%})")
        on, off = rows[code, True], rows[code, False]
        print(f"{code:>8} validity's cost on/off: wall {on['wall'] / off['wall']:.2f}x, "
              f"CPU {on['cpu'] / off['cpu']:.2f}x")
    summary = "; ".join(f"{code} {shares[code, False][0]:.1%} off / {shares[code, True][0]:.1%} on (CPU time "
                        f"{shares[code, False][1]:.1%} / {shares[code, True][1]:.1%})" for code in codes)
    print(f"summary: {args.task} D0, 1 worker, fastest of {args.repeats} rounds, share of the raw-physics ceiling "
          f"per core (validity off / on): {summary}; runs {'identical' if len(work) == 1 else 'DIFFER'} in work done")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="stack", help="a registered task; its D0 is generated")
    parser.add_argument("--num-demos", type=int, default=300, help="successful demos per run")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to compare")
    parser.add_argument("--num-source-demos", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2,
                        help="interleaved rounds over the settings; each setting keeps its fastest round")
    parser.add_argument("--sections", nargs="+", choices=("workers", "share"), default=["workers", "share"])
    parser.add_argument("--physics-steps", type=int, default=100_000, help="raw mj_step calls per rate measurement")
    parser.add_argument("--state-demos", type=int, default=50, help="kept demos whose states time raw physics")
    parser.add_argument("--baseline", type=Path, help="share: also run this checkout of mgtorch, side by side")
    parser.add_argument("--one-run", help=argparse.SUPPRESS)  # JSON spec: one share run in this process
    args = parser.parse_args()
    if args.one_run:
        print(json.dumps(one_run(json.loads(args.one_run))))
        return
    from mgtorch.datagen.task_kind import task_kind  # this checkout's (the runs in --baseline do not need it)
    from mgtorch.errors import MGTorchError

    try:
        task_kind(args.task).get_task(args.task, "D0")
    except MGTorchError as e:
        parser.error(str(e))

    print(f"bench/generate.py: {args.task} D0, transform, {args.num_demos} demos per run, workers {args.workers}, "
          f"{os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    with tempfile.TemporaryDirectory(prefix="mgtorch-bench-") as tmp:
        source = Path(tmp) / f"source_{args.task}_D0.hdf5"
        t0 = time.perf_counter()
        rec = task_kind(args.task).record_sources(args.task, "D0", args.num_source_demos, source, seed=args.seed,
                                                  progress=False)
        print(f"recorded {rec.num_demos} source demos in {rec.num_attempts} attempts "
              f"({time.perf_counter() - t0:.1f} s)")
        for section in args.sections:
            print(f"\n[{section}]")
            (workers_section if section == "workers" else share_section)(args, source, Path(tmp))


if __name__ == "__main__":
    main()
