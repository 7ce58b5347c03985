"""Control-step throughput of the Stack environment beside raw `mujoco.mj_step` of the same model, in one run.

    .venv/bin/python bench/env_step.py --seconds 3

Raw physics: a fresh `MjData` of `env.model`, set to the same scene state (robot, cubes, controller target),
stepped `n_substeps` physics steps per call like one control step. Control: `env.step` with random small delta
actions, and `env.step` inside scripted demonstrations (also timed with the demonstrator's own work).

Each control run records the states it visits, and raw physics is timed from exactly those states right after
each chunk (200 steps, or one demo), so a run with more contacts (a grasped cube on another) is compared with
physics of the same cost under the same machine load. The overhead fraction,
1 - (control steps/s * n_substeps) / raw mj_step/s, is the share of a control step spent outside MuJoCo's
physics (Python bookkeeping, null-space update, observations, success checks). Raw physics of the resting start
scene is also timed before and after everything: their spread shows drift in machine load.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import dataclass

import mujoco
import numpy as np

from mgtorch.demos.scripted import get_script
from mgtorch.envs.base import STATE_SPEC, ManipulationEnv
from mgtorch.envs.factory import make_env

CHUNK = 200  # control steps between returns to the start state (keeps the random walk near home)
clock = time.perf_counter


@dataclass
class Run:
    """Timings of one control run and of raw physics from the states it visited."""

    steps: int = 0
    step_s: float = 0.0  # inside env.step
    script_s: float = 0.0  # inside the demonstrator (drawing the next action)
    raw_s: float = 0.0  # n_substeps mj_step calls from each visited state
    demos: int = 0
    successes: int = 0

    def control_rate(self, with_script: bool = False) -> float:
        return self.steps / (self.step_s + (self.script_s if with_script else 0.0))

    def raw_rate(self, n_substeps: int) -> float:
        return self.steps * n_substeps / self.raw_s


def raw_continuous(env: ManipulationEnv, state: np.ndarray, seconds: float) -> float:
    """mj_step/s of env.model on a fresh MjData, stepping on from `state` in calls of n_substeps steps."""
    m, n = env.model, env.n_substeps
    d = mujoco.MjData(m)
    calls, elapsed = 0, 0.0
    while elapsed < seconds:
        mujoco.mj_setState(m, d, state, STATE_SPEC)
        mujoco.mj_forward(m, d)
        t0 = clock()
        for _ in range(CHUNK):
            mujoco.mj_step(m, d, nstep=n)
        elapsed += clock() - t0
        calls += CHUNK
    return calls * n / elapsed


def raw_time(env: ManipulationEnv, d: mujoco.MjData, states: list[np.ndarray]) -> float:
    """Seconds of n_substeps mj_step calls from each of `states` [S] on `d`, a fresh MjData of env.model."""
    m, n = env.model, env.n_substeps
    elapsed = 0.0
    for s in states:
        mujoco.mj_setState(m, d, s, STATE_SPEC)
        mujoco.mj_forward(m, d)
        t0 = clock()
        mujoco.mj_step(m, d, nstep=n)
        elapsed += clock() - t0
    return elapsed


def random_actions(env: ManipulationEnv, state: np.ndarray, seconds: float, seed: int) -> Run:
    """env.step with small random delta actions (|a_arm| <= 0.2, random gripper) from `state`."""
    rng = np.random.default_rng(seed)
    d = mujoco.MjData(env.model)
    run = Run()
    while run.step_s < seconds:
        env.set_state(state)
        arm = rng.uniform(-0.2, 0.2, (CHUNK, 6))
        visited = []
        for a in np.concatenate([arm, rng.uniform(-1, 1, (CHUNK, 1))], axis=1):
            visited.append(env.get_state())
            t0 = clock()
            env.step(a)
            run.step_s += clock() - t0
        run.raw_s += raw_time(env, d, visited)  # right after, so a change in machine load hits both alike
        run.steps += len(visited)
    return run


def scripted_demos(env: ManipulationEnv, seconds: float, seed: int) -> Run:
    """env.step driven by the task's scripted demonstrator, one reset per demo (resets are not timed)."""
    script = get_script(env.task.name)
    d = mujoco.MjData(env.model)
    run = Run()
    while run.step_s + run.script_s < seconds:
        env.reset(seed=seed + run.demos)
        actions = script(env, np.random.default_rng([seed, run.demos, 1]))
        visited = []
        for _ in range(env.task.horizon):
            s = env.get_state()
            t0 = clock()
            a = next(actions, None)
            t1 = clock()
            run.script_s += t1 - t0
            if a is None:
                break
            _, _, done, _ = env.step(a)
            run.step_s += clock() - t1
            visited.append(s)
            if done:
                run.successes += 1
                break
        run.raw_s += raw_time(env, d, visited)
        run.steps += len(visited)
        run.demos += 1
    return run


def overhead(control_rate: float, n_substeps: int, raw_rate: float) -> float:
    return 1.0 - control_rate * n_substeps / raw_rate


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="duration of each measurement (s)")
    parser.add_argument("--task", default="stack")
    parser.add_argument("--variant", default="D0")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = make_env(args.task, args.variant)
    env.reset(seed=args.seed)
    start = env.get_state()
    n = env.n_substeps

    raw_before = raw_continuous(env, start, args.seconds)
    rand = random_actions(env, start, args.seconds, args.seed)
    demo = scripted_demos(env, args.seconds, args.seed)
    raw_after = raw_continuous(env, start, args.seconds)

    physics_hz = round(1.0 / env.model.opt.timestep)
    print(f"{args.task} {args.variant}: {physics_hz} Hz physics, {env.cfg.control_hz} Hz control, "
          f"n_substeps={n}, nv={env.model.nv}, mujoco {mujoco.__version__}, {args.seconds:g} s per run")
    print(f"raw mj_step/s, resting start scene:   {raw_before:9.0f} before, {raw_after:9.0f} after")
    rows = [
        (f"random small delta actions ({rand.steps} steps)", rand, False),
        (f"scripted demos, env.step ({demo.demos} demos, {demo.successes} solved, {demo.steps} steps)",
         demo, False),
        ("scripted demos incl. the demonstrator", demo, True),
    ]
    for label, run, with_script in rows:
        rate, raw = run.control_rate(with_script), run.raw_rate(n)
        print(label)
        print(f"  raw mj_step/s (same states):        {raw:9.0f}")
        print(f"  control steps/s:                    {rate:9.1f}")
        print(f"  equivalent physics steps/s:         {rate * n:9.0f}")
        print(f"  overhead fraction:                  {overhead(rate, n, raw):9.3f}")
    r, s = rand.control_rate(), demo.control_rate()
    print(f"summary: random {r:.0f} ctrl/s = {r * n:.0f} physics/s vs raw {rand.raw_rate(n):.0f} mj_step/s "
          f"(overhead {overhead(r, n, rand.raw_rate(n)):.3f}) | scripted {s:.0f} ctrl/s vs raw "
          f"{demo.raw_rate(n):.0f} (overhead {overhead(s, n, demo.raw_rate(n)):.3f}; "
          f"{overhead(demo.control_rate(True), n, demo.raw_rate(n)):.3f} with the demonstrator)")


if __name__ == "__main__":
    main()
