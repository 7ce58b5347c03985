"""Generation throughput: successful demos per minute on Stack D0 with 1 and 2 workers, measured side by side.

    .venv/bin/python bench/generate.py [--num-demos 300] [--workers 1 2] [--num-source-demos 10]

One source file is recorded once (scripted demonstrator, D0) and every worker count then runs the same job
(`run_generation`, transform adapter, default DatagenConfig, low-dim observations, seed 0) into a fresh out
folder. The clock runs around the whole `run_generation` call, so it includes loading the sources, the
worker pool's start-up (forkserver: each worker imports torch and builds its own MuJoCo env) and writing the
files; the runner's own `wall_time_s` (from just before the pool starts) is printed beside it, and so is its
`pool_start_s` (the forkserver's start, which imports torch once: a fixed cost of about a second that short runs
feel), with the rate it would give without it. Because
attempt a always uses the streams of (seed, a), every worker count writes the same demos, so the runs do the
same work and their ratio is a pure speed-up. The host is a shared VM whose speed drifts by 10-20% over a minute,
so the worker counts run in interleaved rounds (`--repeats`) and each keeps its fastest round.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import tempfile
import time
from pathlib import Path

import mujoco

from mgtorch.datagen.config import GenerateConfig, TaskConfig
from mgtorch.datagen.runner import run_generation
from mgtorch.demos.record import record_source_demos
from mgtorch.envs.base import ManipulationEnv


def _physics_rate(steps: int) -> float:
    """Raw mj_step/s of the Stack scene in this process (no controller, no pipeline)."""
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(env.model, env.data)
    return steps / (time.perf_counter() - t0)


def physics_ceiling(workers: int, steps: int = 100_000) -> float:
    """How much faster `workers` processes step raw physics than one, on this host right now: the most any
    pipeline can scale by. (A VM's vCPUs are not always independent: this has read from 1.5x to 2.0x here.)"""
    one = _physics_rate(steps)
    with mp.get_context("fork").Pool(workers) as pool:  # fork is safe here: this process has run no torch op
        many = sum(pool.map(_physics_rate, [steps] * workers))
    return many / one


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-demos", type=int, default=300, help="successful demos per run")
    parser.add_argument("--workers", type=int, nargs="+", default=[1, 2], help="worker counts to compare")
    parser.add_argument("--num-source-demos", type=int, default=10)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--repeats", type=int, default=2,
                        help="rounds over the worker counts, interleaved; each count keeps its fastest round")
    args = parser.parse_args()

    print(f"bench/generate.py: Stack D0, transform, {args.num_demos} demos per run, workers {args.workers}, "
          f"{os.cpu_count()} CPUs, OMP_NUM_THREADS={os.environ.get('OMP_NUM_THREADS', 'unset')}")
    with tempfile.TemporaryDirectory(prefix="mgtorch-bench-") as tmp:
        source = Path(tmp) / "source_stack_D0.hdf5"
        t0 = time.perf_counter()
        rec = record_source_demos("stack", "D0", args.num_source_demos, source, seed=args.seed, progress=False)
        print(f"recorded {rec.num_demos} source demos in {rec.num_attempts} attempts "
              f"({time.perf_counter() - t0:.1f} s)\n")

        header = (f"{'workers':>7} {'demos':>5} {'attempts':>8} {'success':>7} {'wall s':>7} {'runner s':>8} "
                  f"{'demos/min':>9} {'attempts/s':>10} {'pool start s':>12} {'demos/min w/o start':>19}")
        print(header)
        print("-" * len(header))
        rows: dict[int, dict] = {}
        ceilings = []
        for rnd in range(args.repeats):  # interleaved rounds, so a slow spell of the host hits every count alike
            ceilings.append(physics_ceiling(max(args.workers)))
            for w in args.workers:
                cfg = GenerateConfig(task=TaskConfig(name="stack", variant="D0"), source=str(source),
                                     out=str(Path(tmp) / f"workers{w}_round{rnd}"), num_demos=args.num_demos,
                                     workers=w, seed=args.seed, progress=False)
                t0 = time.perf_counter()
                stats = run_generation(cfg)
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
    print(f"summary: Stack D0 generation {summary}; success rate {base['success_rate']:.1%} over "
          f"{base['num_attempts']} attempts; runs {'identical' if same else 'DIFFER'} in work done; "
          f"pool start-up included")


if __name__ == "__main__":
    main()
