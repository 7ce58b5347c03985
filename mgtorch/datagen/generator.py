"""One generation attempt: select sources, adapt each subtask segment, interpolate, execute with noise.

Pure: takes an environment already reset to the new scene and returns the recorded trajectory and its outcome;
the runner (mgtorch/datagen/runner.py) decides what to store.

Per subtask the robot is sent (MimicGen's waypoint semantics)::

    transit:  n poses at k / (n + 1), k = 1..n, from the transit start to the segment's first pose,
              then num_fixed_steps copies of that first pose            (noise: datagen.transit_noise)
    segment:  the plan's poses 0, 1, ..., len - 1                       (noise: datagen.action_noise)

so the first pose is where the interpolation ends and is executed once: n + num_fixed_steps + len steps. The
next subtask's transit starts from this subtask's last *planned* target (noise-free, as MimicGen's waypoints
are), not from the noisy target the controller was last given; with `interpolate_from_last_target=false` it
starts from the measured end-effector pose instead. See docs/differences.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from mgtorch.adapt.base import Adapter, ArrayPlan
from mgtorch.datagen.config import DatagenConfig
from mgtorch.datagen.feasibility import infeasibility, kinematics
from mgtorch.datagen.planning import TransitFailed
from mgtorch.datagen.selection import SelectionContext, get_selection, nearest_symmetric_frame
from mgtorch.datagen.source import SourceDemo, offset_boundaries
from mgtorch.datagen.transit import skill_start, transit, transit_poses  # noqa: F401  (transit_poses: re-exported)
from mgtorch.demos.record import EpisodeRecorder, SuccessHold
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.controller import OSCController, clip_unit
from mgtorch.envs.task import SubtaskSpec
from mgtorch.errors import SimulationError


@dataclass
class AttemptResult:
    success: bool
    problematic: bool
    failed_subtask: str | None  # first subtask whose termination signal never turned on, or the last one
    src_demo_indices: list[int]
    recorder: EpisodeRecorder | None
    num_steps: int
    error: str = ""
    subtask_steps: list[int] = field(default_factory=list)
    abort_reason: str = ""  # ended before executing a segment: infeasible targets or no transit (stats: aborted)


def _subtask_specs(env: ManipulationEnv, cfg: DatagenConfig) -> tuple[SubtaskSpec, ...]:
    specs = env.task.subtasks
    if cfg.subtask_term_offset_range is None:
        return specs
    ranges = cfg.subtask_term_offset_range
    if len(ranges) != len(specs):
        from mgtorch.errors import ConfigError

        raise ConfigError(f"datagen.subtask_term_offset_range has {len(ranges)} entries, task "
                          f"{env.task.name!r} has {len(specs)} subtasks")
    return tuple(SubtaskSpec(s.name, s.object_ref, s.term_signal, (int(r[0]), int(r[1])), s.holds)
                 for s, r in zip(specs, ranges, strict=True))


def _symmetry(env: ManipulationEnv, spec: SubtaskSpec, cfg: DatagenConfig) -> int:
    if not cfg.object_symmetry or spec.object_ref is None:
        return 1
    return int(env.task.symmetries.get(spec.object_ref, 1))


def _select(env, sources, bounds, i, spec, cfg, rng, T_start) -> int:
    """Index of the source for subtask i; T_start [4, 4] is where its transit will start."""
    starts = [b[i][0] for b in bounds]
    ctx = SelectionContext(
        src_object_poses=None if spec.object_ref is None else
        np.stack([s.object_poses[spec.object_ref][st] for s, st in zip(sources, starts, strict=True)]),
        cur_object_pose=None if spec.object_ref is None else env.object_pose(spec.object_ref),
        src_eef_poses=np.stack([s.target_poses[st] for s, st in zip(sources, starts, strict=True)]),
        cur_eef_pose=T_start, nn_k=cfg.nn_k, pos_weight=cfg.select_pos_weight, rot_weight=cfg.select_rot_weight,
        symmetry=_symmetry(env, spec, cfg))
    return get_selection(cfg.selection)(ctx, rng)


def generate_attempt(env: ManipulationEnv, sources: list[SourceDemo], adapter: Adapter, cfg: DatagenConfig,
                     rng: np.random.Generator, record: bool = True) -> AttemptResult:
    """Run one attempt in the scene `env` is in now. Never raises for simulator failures (problematic)."""
    specs = _subtask_specs(env, cfg)
    bounds = [offset_boundaries(s.bounds, specs, rng) for s in sources]
    max_steps = cfg.max_steps or env.task.horizon
    rec = EpisodeRecorder(env) if record else None
    src_idx: list[int] = []
    done = SuccessHold(cfg.success_hold_steps)
    over = False  # success has held long enough (stop_on_success) or the step budget is spent
    failed: str | None = None
    steps = 0
    subtask_steps: list[int] = []
    # the pose the next transit starts from: the last *planned* target (noise-free; MimicGen's waypoints), at the
    # start the commanded pose after reset (the measured pose there, before the objects settle)
    T_last = env.last_target.copy()
    chosen = -1
    try:
        for i, spec in enumerate(specs):
            T_start = T_last if cfg.interpolate_from_last_target else env.eef_pose()
            if i == 0 or cfg.select_src_per_subtask:
                chosen = _select(env, sources, bounds, i, spec, cfg, rng, T_start)
            src_idx.append(chosen)
            src = sources[chosen]
            start, end = bounds[chosen][i]
            if cfg.skill_radius > 0 and spec.object_ref is not None:  # the skill part only; the rest is transit
                start += skill_start(src.target_poses[start:end], src.object_poses[spec.object_ref][start],
                                     cfg.skill_radius)
            T_obj_src = None if spec.object_ref is None else src.object_poses[spec.object_ref][start]
            T_obj_now = turn = None
            if spec.object_ref is not None:  # of a symmetric object's equivalent frames, the source's nearest
                T_obj_now = env.object_pose(spec.object_ref)
                turn = nearest_symmetric_frame(T_obj_now, T_obj_src, _symmetry(env, spec, cfg))
                T_obj_now = T_obj_now @ turn
            plan = adapter.plan(src.target_poses[start:end], T_obj_src, T_obj_now, spec.object_ref, turn)
            grip = src.gripper[start:end, 0]
            # Transit: the interpolation ends on the plan's first pose, which the loop below executes as tick 0, so it
            # is sent once and with the segment's noise (not n - 1 poses at k / n, then the first pose twice)
            signal_seen = spec.term_signal is None
            try:
                if cfg.feasibility:
                    _check_feasible(env, plan)
                held = spec.holds if spec.holds is not None and env.is_grasping(spec.holds) else None
                poses = transit(env, cfg, T_start, plan.first_target(), held)
            except TransitFailed as e:
                return AttemptResult(False, False, spec.name, src_idx, rec, steps, e.reason, subtask_steps,
                                     e.reason)
            for T in poses:
                _execute(env, rec, T, grip[0], cfg.transit_noise, rng)
                steps += 1
            for k in range(len(plan)):
                T = plan.target(k, env)  # closed-loop plans (dmp) read the scene now
                T_last = T  # planned, before noise: where the next transit starts
                succ = _execute(env, rec, T, grip[k], cfg.action_noise, rng)
                steps += 1
                over = (done.update(succ) and cfg.stop_on_success) or steps >= max_steps
                if not signal_seen and env.task.subtask_signals(env)[spec.term_signal]:
                    signal_seen = True
                if (cfg.abort_on_constraint and spec.holds and k >= 3 and grip[k] > 0
                        and not env.is_grasping(spec.holds)):
                    failed = spec.name  # the held object slipped: abort at once
                    return AttemptResult(False, False, failed, src_idx, rec, steps, "constraint violated",
                                         subtask_steps)
                if over:
                    break
            subtask_steps.append(steps)
            if failed is None and not signal_seen:
                failed = spec.name
            if over:
                break
    except SimulationError as e:
        return AttemptResult(False, True, None, src_idx, rec, steps, str(e), subtask_steps)
    success = done.reached
    if not success and failed is None:
        failed = specs[-1].name
    return AttemptResult(success, False, None if success else failed, src_idx, rec, steps, "", subtask_steps)


def _check_feasible(env: ManipulationEnv, plan) -> None:
    """Raise TransitFailed(reason) when IK misses too many targets of the plan (`infeasibility`; closed-loop plans:
    their first target only)."""
    targets = plan.targets if isinstance(plan, ArrayPlan) else plan.first_target()[None]
    reason = infeasibility(kinematics(str(env.task.xml_file)), targets, env.data.qpos[env.arm_qpos])
    if reason:
        raise TransitFailed(reason)


def _execute(env: ManipulationEnv, rec: EpisodeRecorder | None, T_target: np.ndarray, gripper: float,
             noise: float, rng: np.random.Generator) -> bool:
    """Delta action towards T_target from the measured pose, plus Gaussian noise, clipped; one env step."""
    action = np.empty(7)
    arm_action(env.controller, env.data, T_target, gripper, noise, rng, action)
    return act_recorded(env, action, rec)


def arm_action(controller: OSCController, data: mujoco.MjData, T_target: np.ndarray, gripper: float, noise: float,
               rng: np.random.Generator, out: np.ndarray) -> None:
    """One arm's 7 action values into `out`: the delta towards T_target from the measured pose plus Gaussian
    noise (6 draws from `rng` when noise > 0), clipped to [-1, 1], then the gripper command."""
    arm = out[:6]
    arm[:] = controller.target_to_delta(data, T_target[:3, 3], T_target[:3, :3])
    if noise > 0:
        arm += rng.normal(0.0, noise, 6)
    clip_unit(arm, out=arm)
    out[6] = gripper


def act_recorded(env: ManipulationEnv, action: np.ndarray, rec: EpisodeRecorder | None) -> bool:
    """One env step with `action`, recorded by `rec` (its observation before, the action after); the success."""
    if rec is not None:
        rec.before_step()
    succ = env.act(action)
    if rec is not None:
        rec.after_step(action, succ)
    return succ
