"""One two-arm generation attempt (DexMimicGen's rules over MimicGen's per-arm machinery).

Each arm runs its own program over its subtask list: wait (if its type says so), transit, segment, as the
single-arm generator does (mgtorch/datagen/generator.py: the same selection, adapters, transit poses, noise); one env
step executes both arms' current targets. The types decide the waits and what is shared:

    parallel      the arm selects its own source segment and object transform and starts when it gets there;
    coordination  both arms start on the same step (the step after the later one arrived; the first to arrive
                  holds its pose until then, the later one for that step), with one source demo, one
                  object transform, and the same source time window [max(start_0, start_1), min(end_0, end_1))
                  of both arms' segments (the window ends at the demo's end for a final subtask): their transits
                  and segments have equal length and run step for step as in the source;
    sequential    the arm holds its pose until the other arm has finished the subtask named by `after`; its
                  source window starts no earlier than where that subtask ended in the same source demo (the
                  source's arm waited too), so the segment is transformed against the object where it was when
                  the source's wait ended, not before the other arm moved it.

An arm that has finished its list holds its last planned target. An attempt succeeds when the task's predicate
holds on its last step: it ends `success_hold_steps` steps after the predicate first held if it held throughout,
else when both arms' lists are done (MimicGen's single-arm generator counts a predicate that held once, however
briefly; a tray lifted level for a moment while the arms pull it into a tilt is not lifted level).
`datagen.subtask_types=parallel` treats every subtask as parallel (the ablation). Failures are counted per arm:
`failed_subtask` is `robot<a>/<subtask>`, the first subtask (in time) whose termination signal never turned on,
or the last one to end when the task failed at its end.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from mgtorch.adapt.base import Adapter, SegmentPlan
from mgtorch.datagen.bimanual_source import BimanualSource
from mgtorch.datagen.config import DatagenConfig
from mgtorch.datagen.generator import AttemptResult, _select, _symmetry, act_recorded, arm_action, transit_poses
from mgtorch.datagen.selection import nearest_symmetric_frame
from mgtorch.datagen.source import offset_boundaries
from mgtorch.demos.bimanual import BimanualRecorder
from mgtorch.demos.record import SuccessHold
from mgtorch.envs.bimanual.env import BimanualEnv
from mgtorch.envs.bimanual.task import ArmSubtask, all_parallel
from mgtorch.errors import ConfigError, SimulationError

SUBTASK_TYPE_MODES = ("declared", "parallel")


class Command(NamedTuple):
    """What an arm's program asks of one env step."""

    T: np.ndarray  # [4, 4] T_world_target
    gripper: float
    noise: float  # sigma of the action noise on this step
    phase: str  # "wait" | "transit" | "segment" | "done"
    subtask: str = ""  # the subtask the command belongs to (waits: the one waited to start)


@dataclass
class _Shared:
    """What the two programs see of each other."""

    tick: int = 0
    # arm -> subtask -> the tick of its segment's last step: whichever program runs first on a step, an arm waiting
    # for it starts on the step after that one
    finished: tuple[dict[str, int], dict[str, int]] = field(default_factory=lambda: ({}, {}))
    arrived: dict[str, set[int]] = field(default_factory=dict)  # coordination subtask -> arms waiting at it
    ready_tick: dict[str, int] = field(default_factory=dict)  # the tick on which both had arrived
    coordinated: dict[str, list[tuple[int, SegmentPlan, np.ndarray]]] = field(default_factory=dict)
    failed: list[tuple[int, str]] = field(default_factory=list)  # (tick, robot<a>/<subtask>)
    src_idx: tuple[list[int], list[int]] = field(default_factory=lambda: ([], []))
    last_end: tuple[int, str] = (-1, "")


def arm_specs(env: BimanualEnv, mode: str) -> tuple[tuple[ArmSubtask, ...], ...]:
    """Both arms' subtask lists as `datagen.subtask_types` says: the task's own types, or all parallel."""
    if mode not in SUBTASK_TYPE_MODES:
        raise ConfigError(f"datagen.subtask_types={mode!r} is not one of {list(SUBTASK_TYPE_MODES)}")
    return env.task.arm_subtasks if mode == "declared" else all_parallel(env.task.arm_subtasks)


def attempt_bounds(sources: list[BimanualSource], specs: tuple[tuple[ArmSubtask, ...], ...],
                   rng: np.random.Generator) -> list[list[list[tuple[int, int]]]]:
    """bounds[a][s][j]: [start, end) of arm a's subtask j in source s this attempt (offsets drawn), with each
    coordination subtask's window the same for both arms and each sequential one's starting no earlier than the
    end of the subtask it waits for (see the module docstring)."""
    bounds = [[offset_boundaries(src.arms[a].bounds, specs[a], rng) for src in sources] for a in range(2)]
    names = [[s.name for s in specs[a]] for a in range(2)]
    for j0, spec in enumerate(specs[0]):
        if spec.kind != "coordination":
            continue
        j1 = names[1].index(spec.name)
        for s, src in enumerate(sources):
            (s0, e0), (s1, e1) = bounds[0][s][j0], bounds[1][s][j1]
            last = j0 == len(specs[0]) - 1 and j1 == len(specs[1]) - 1
            start, end = max(s0, s1), (len(src) if last else min(e0, e1))
            window = (start, max(end, start + 1))
            bounds[0][s][j0] = bounds[1][s][j1] = window
    for a in range(2):
        for j, spec in enumerate(specs[a]):
            if spec.kind != "sequential":
                continue
            k = names[1 - a].index(spec.after)
            for s in range(len(sources)):
                start, end = bounds[a][s][j]
                start = max(start, bounds[1 - a][s][k][1])
                bounds[a][s][j] = (min(start, end - 1), end)
    return bounds


def generate_bimanual_attempt(env: BimanualEnv, sources: list[BimanualSource], adapter: Adapter,
                              cfg: DatagenConfig, rng: np.random.Generator, record: bool = True,
                              trace: list[tuple[Command, Command]] | None = None) -> AttemptResult:
    """Run one two-arm attempt in the scene `env` is in now. Never raises for simulator failures (problematic).
    trace: if given, receives both arms' commands of every executed step."""
    if not cfg.interpolate_from_last_target or cfg.abort_on_constraint:
        raise ConfigError("datagen.interpolate_from_last_target=false and datagen.abort_on_constraint=true are "
                          "single-arm options; leave them at their defaults for a two-arm task")
    specs = arm_specs(env, cfg.subtask_types)
    bounds = attempt_bounds(sources, specs, rng)
    max_steps = cfg.max_steps or env.task.horizon
    rec = BimanualRecorder(env) if record else None
    shared = _Shared()
    done = SuccessHold(cfg.success_hold_steps)
    programs = [_arm_program(env, a, specs, sources, bounds, adapter, cfg, rng, shared) for a in range(2)]
    steps, subtask_steps, succ = 0, [], False
    try:
        while True:
            cmds = [next(p) for p in programs]
            if all(c.phase == "done" for c in cmds):
                break
            if trace is not None:
                trace.append((cmds[0], cmds[1]))
            succ = _execute(env, rec, cmds, rng)
            steps += 1
            shared.tick += 1
            if (done.update(succ) and cfg.stop_on_success) or steps >= max_steps:
                break
    except SimulationError as e:
        return AttemptResult(False, True, None, _flat(shared), rec, steps, str(e), subtask_steps)
    if succ:  # the task's predicate holds when the attempt ends (see the module docstring)
        return AttemptResult(True, False, None, _flat(shared), rec, steps, "", subtask_steps)
    failed = min(shared.failed)[1] if shared.failed else shared.last_end[1] or f"robot0/{specs[0][-1].name}"
    return AttemptResult(False, False, failed, _flat(shared), rec, steps, "", subtask_steps)


def _flat(shared: _Shared) -> list[int]:
    """The chosen source per subtask, robot0's then robot1's."""
    return shared.src_idx[0] + shared.src_idx[1]


def _arm_program(env: BimanualEnv, a: int, specs, sources: list[BimanualSource], bounds, adapter: Adapter,
                 cfg: DatagenConfig, rng: np.random.Generator, shared: _Shared) -> Iterator[Command]:
    """Arm a's commands, one per env step; after each yield the env has executed it."""
    T_last, grip_last = env.last_targets[a].copy(), float(env.last_grippers[a])
    arm_sources = [s.arms[a] for s in sources]
    chosen = -1
    for j, spec in enumerate(specs[a]):
        if spec.kind == "sequential":
            while not (spec.after in shared.finished[1 - a] and shared.tick > shared.finished[1 - a][spec.after]):
                yield Command(T_last, grip_last, 0.0, "wait", spec.name)
        if spec.kind == "coordination":
            waiting = shared.arrived.setdefault(spec.name, set())
            waiting.add(a)
            if len(waiting) == 2 and spec.name not in shared.ready_tick:
                shared.ready_tick[spec.name] = shared.tick
            # both start on the tick after the one on which the second arrived, whichever arm's program runs first
            while not (spec.name in shared.ready_tick and shared.tick > shared.ready_tick[spec.name]):
                yield Command(T_last, grip_last, 0.0, "wait", spec.name)
            if spec.name not in shared.coordinated:
                shared.coordinated[spec.name] = _plan_coordination(env, spec, specs, sources, bounds, adapter, cfg,
                                                                   rng, T_last)
            chosen, plan, grip = shared.coordinated[spec.name][a]
        else:
            if j == 0 or cfg.select_src_per_subtask or chosen < 0:
                chosen = _select(env, arm_sources, bounds[a], j, spec, cfg, rng, T_last)
            plan, grip = _plan(env, arm_sources[chosen], bounds[a][chosen][j], spec, adapter, cfg)
        shared.src_idx[a].append(chosen)
        signal_seen = spec.term_signal is None
        for T in transit_poses(T_last, plan.first_target(), cfg.num_interpolation_steps, cfg.num_fixed_steps):
            yield Command(T, float(grip[0]), cfg.transit_noise, "transit", spec.name)
        for k in range(len(plan)):
            T_last, grip_last = plan.target(k, env), float(grip[k])
            if k == len(plan) - 1:
                shared.finished[a][spec.name] = shared.tick
            yield Command(T_last, grip_last, cfg.action_noise, "segment", spec.name)
            if not signal_seen and env.task.subtask_signals(env)[spec.term_signal]:
                signal_seen = True
        name = f"robot{a}/{spec.name}"
        if not signal_seen:
            shared.failed.append((shared.tick, name))
        shared.last_end = max(shared.last_end, (shared.tick, name))
    while True:
        yield Command(T_last, grip_last, 0.0, "done")


def _plan(env: BimanualEnv, src, window: tuple[int, int], spec: ArmSubtask, adapter: Adapter,
          cfg: DatagenConfig, turn_and_now: tuple[np.ndarray, np.ndarray] | None = None
          ) -> tuple[SegmentPlan, np.ndarray]:
    """The adapter's plan of `src`'s segment `window` against the reference object's pose now, and its gripper."""
    start, end = window
    T_obj_src = T_obj_now = turn = None
    if spec.object_ref is not None:
        T_obj_src = src.object_poses[spec.object_ref][start]
        if turn_and_now is None:
            T_obj_now = env.object_pose(spec.object_ref)
            turn = nearest_symmetric_frame(T_obj_now, T_obj_src, _symmetry(env, spec, cfg))
            T_obj_now = T_obj_now @ turn
        else:
            turn, T_obj_now = turn_and_now
    plan = adapter.plan(src.target_poses[start:end], T_obj_src, T_obj_now, spec.object_ref, turn)
    return plan, src.gripper[start:end, 0]


def _plan_coordination(env: BimanualEnv, spec: ArmSubtask, specs, sources: list[BimanualSource], bounds,
                       adapter: Adapter, cfg: DatagenConfig, rng: np.random.Generator, T_start: np.ndarray
                       ) -> list[tuple[int, SegmentPlan, np.ndarray]]:
    """Both arms' plans of a coordination subtask: one source (selected on robot0's segment starts), one object
    frame and so one transform, the same time window."""
    js = [[s.name for s in specs[a]].index(spec.name) for a in range(2)]
    chosen = _select(env, [s.arms[0] for s in sources], bounds[0], js[0], spec, cfg, rng, T_start)
    src = sources[chosen]
    frame = None
    if spec.object_ref is not None:
        T_obj_src = src.arms[0].object_poses[spec.object_ref][bounds[0][chosen][js[0]][0]]
        T_now = env.object_pose(spec.object_ref)
        turn = nearest_symmetric_frame(T_now, T_obj_src, _symmetry(env, spec, cfg))
        frame = (turn, T_now @ turn)
    out = []
    for a in range(2):
        plan, grip = _plan(env, src.arms[a], bounds[a][chosen][js[a]], spec, adapter, cfg, frame)
        out.append((chosen, plan, grip))
    return out


def _execute(env: BimanualEnv, rec: BimanualRecorder | None, cmds: list[Command], rng: np.random.Generator) -> bool:
    """Both arms' delta actions towards their targets from the measured poses, plus noise, clipped; one env step."""
    action = np.empty(14)
    for a, c in enumerate(cmds):
        arm_action(env.arms[a].controller, env.data, c.T, c.gripper, c.noise, rng, action[7 * a:7 * a + 7])
    return act_recorded(env, action, rec)
