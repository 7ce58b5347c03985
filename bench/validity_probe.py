"""What measuring physical validity costs: the same generated attempts with no probe, with `ValidityProbe` (the
physics stepped one `mj_step` at a time from Python) and with `RolloutValidityProbe` (each chunk in one
`mujoco.rollout` call), in one process, in interleaved rounds; each setting keeps its lowest CPU time.

    .venv/bin/python bench/validity_probe.py [--task stack] [--attempts 40] [--repeats 5]

Every setting runs attempts 0..N-1 with the same streams, so the work is identical (the script checks that the
recorded states agree bit for bit). Prints CPU ms per control step for each and the ratios to no probe.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from mgtorch.adapt.registry import adapter_from_config
from mgtorch.datagen.config import AdaptConfig, DatagenConfig
from mgtorch.datagen.runner import run_attempt
from mgtorch.datagen.source import load_source_demos
from mgtorch.datagen.validity import ValidityProbe
from mgtorch.datagen.validity_rollout import RolloutValidityProbe
from mgtorch.demos.record import record_source_demos
from mgtorch.envs.base import ManipulationEnv


def run(env: ManipulationEnv, sources: list, probe_type: type | None, attempts: int) -> tuple[float, int, list]:
    """CPU seconds, control steps and the last state of each attempt, for attempts 0..attempts-1."""
    adapter = adapter_from_config(AdaptConfig(name="transform"))
    probe = probe_type(env) if probe_type else None
    steps, last = 0, []
    t0 = time.process_time()
    for a in range(attempts):
        r = run_attempt(env, sources, adapter, DatagenConfig(), 0, a, probe)
        if probe is not None and r.success:
            probe.result()
        steps += len(r.recorder)
        last.append(env.get_state())
    return time.process_time() - t0, steps, last


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--task", default="stack")
    ap.add_argument("--attempts", type=int, default=40)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "src.hdf5"
        record_source_demos(args.task, "D0", 10, src, progress=False)
        env = ManipulationEnv(task=args.task)
        sources = load_source_demos(src, env.task)
        settings = {"none": None, "ValidityProbe": ValidityProbe, "RolloutValidityProbe": RolloutValidityProbe}
        best: dict[str, float] = {}
        reference = None
        for rnd in range(args.repeats):
            for name, probe_type in settings.items():
                cpu, steps, last = run(env, sources, probe_type, args.attempts)
                if reference is None:
                    reference = last
                same = all(np.array_equal(a, b) for a, b in zip(reference, last, strict=True))
                best[name] = min(best.get(name, np.inf), cpu)
                print(f"round {rnd} {name:>20}: {cpu:6.2f} s CPU, {steps} control steps, "
                      f"{1e3 * cpu / steps:.3f} ms/step, states {'identical' if same else 'DIFFER'}")
        print(f"\n{args.task} D0, {args.attempts} attempts, lowest CPU time of {args.repeats} rounds:")
        for name in settings:
            print(f"{name:>20}: {1e3 * best[name] / steps:.3f} ms per control step, "
                  f"{best[name] / best['none']:.2f}x no probe")


if __name__ == "__main__":
    main()
