"""Physical validity of recorded motion, measured at every 500 Hz physics step by re-simulating a demo.

    python -m mgtorch.datagen.validity data/generated/stack_D0_transform/demo.hdf5 [--demos N] [--out FILE.json]

A demo is restored to its first state and its actions are executed as `ManipulationEnv.step` executes them, but
the physics steps one at a time so that every step is seen; after each control step the simulated state must equal
the stored one bit for bit (a `DatasetError` otherwise), so the numbers describe the demo in the file and nothing
else. One sample per physics step: the state the step starts from (joint positions and speeds) and what MuJoCo
computed in that step (actuator torques, contacts and their forces).

What is measured against the Franka Panda's datasheet (arm joints only, named by `ARM_JOINTS`):
- speed: |qdot| / speed limit;
- torque: |qfrc_actuator + qfrc_applied| / torque limit. MuJoCo sums every actuator's torque on a joint (the
  Cartesian site actuators through the Jacobian, joint motors) into qfrc_actuator and clamps it there to the joint's
  `actuatorfrcrange` when the model sets one; a torque written into qfrc_applied (the null-space term, in one
  version of the controller) bypasses that clamp. Their sum is what the joint receives from the drive.
  `torque_with_gravity` adds the gravity compensation MuJoCo applies apart from the actuators (body `gravcomp`
  without the joint's `actuatorgravcomp`): a real motor holds that weight too;
- limit: radians past the joint's range (MuJoCo's joint limits are soft, so a pushed joint goes past its stop).
Contacts: the deepest penetration (-dist) over all contacts and over robot-table contacts, and the largest total
normal force (`mj_contactForce`, summed over the step's contacts) between robot geoms (bodies `ROBOT_BODIES`) and
the `table` geom.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from mgtorch.data.robomimic_format import _data_group, _load_env_args, _open, _sorted_demos
from mgtorch.envs.base import ARM_JOINTS, ManipulationEnv
from mgtorch.envs.registry import task_names
from mgtorch.errors import ConfigError, DatasetError, MGTorchError

# Franka Emika Panda datasheet, joints 1-7
SPEED_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # N m
LIMIT_TOLERANCE = 1e-3  # rad past a joint's range that counts a step as violating it
ROBOT_BODIES = ("link0", "link1", "link2", "link3", "link4", "link5", "link6", "link7", "hand", "left_finger",
                "right_finger")
TABLE_GEOM = "table"


@dataclass
class JointChannel:
    """One per-joint quantity over physics steps: its largest value per joint, and how many steps exceed a
    threshold (per joint, and on any joint). Lists in `ARM_JOINTS` order, so the record is plain JSON."""

    max_per_joint: list[float] = field(default_factory=lambda: [0.0] * len(ARM_JOINTS))
    over_per_joint: list[int] = field(default_factory=lambda: [0] * len(ARM_JOINTS))
    over_any: int = 0

    def merge(self, other: JointChannel) -> None:
        self.over_any += other.over_any
        self.over_per_joint = [a + b for a, b in zip(self.over_per_joint, other.over_per_joint, strict=True)]
        self.max_per_joint = [max(a, b) for a, b in zip(self.max_per_joint, other.max_per_joint, strict=True)]


CHANNELS = ("speed", "torque", "torque_with_gravity", "limit")


@dataclass
class PhysicalValidity:
    """Accumulated measurements of some demos; `merge` adds counts and takes the larger maxima, so demos measured
    in different processes or before a resume combine into what measuring them together gives."""

    num_demos: int = 0
    num_steps: int = 0  # physics steps
    speed: JointChannel = field(default_factory=JointChannel)  # |qdot| / SPEED_LIMITS, threshold 1
    torque: JointChannel = field(default_factory=JointChannel)  # |qfrc_actuator + qfrc_applied| / TORQUE_LIMITS
    torque_with_gravity: JointChannel = field(default_factory=JointChannel)  # ... + gravity compensation
    limit: JointChannel = field(default_factory=JointChannel)  # rad past the range, threshold LIMIT_TOLERANCE
    penetration_max: float = 0.0  # m, -dist of the deepest contact
    penetration_max_geoms: list[str] = field(default_factory=list)  # its two geoms
    robot_table_penetration_max: float = 0.0  # m
    robot_table_force_max: float = 0.0  # N, normal force summed over one step's robot-table contacts
    robot_table_contact_steps: int = 0

    def __post_init__(self) -> None:  # from a JSON record (progress.json)
        for name in CHANNELS:
            if isinstance(getattr(self, name), dict):
                setattr(self, name, JointChannel(**getattr(self, name)))

    def merge(self, other: PhysicalValidity) -> None:
        self.num_demos += other.num_demos
        self.num_steps += other.num_steps
        for name in CHANNELS:
            getattr(self, name).merge(getattr(other, name))
        if other.penetration_max > self.penetration_max:
            self.penetration_max, self.penetration_max_geoms = other.penetration_max, other.penetration_max_geoms
        self.robot_table_penetration_max = max(self.robot_table_penetration_max, other.robot_table_penetration_max)
        self.robot_table_force_max = max(self.robot_table_force_max, other.robot_table_force_max)
        self.robot_table_contact_steps += other.robot_table_contact_steps

    def report(self) -> dict:
        """The summary `stats.json` and the command line give: fractions of physics steps, maxima, the limits."""
        n = max(self.num_steps, 1)
        out: dict = {"num_demos": self.num_demos, "num_physics_steps": self.num_steps, "joints": list(ARM_JOINTS)}
        for name in CHANNELS[:3]:
            ch = getattr(self, name)
            out[f"{name}_over_fraction"] = ch.over_any / n
            out[f"{name}_ratio_max"] = max(ch.max_per_joint)
            out[f"{name}_ratio_max_per_joint"] = ch.max_per_joint
            out[f"{name}_over_fraction_per_joint"] = [c / n for c in ch.over_per_joint]
        out |= {"limit_violation_max_rad": max(self.limit.max_per_joint),
                "limit_violation_fraction": self.limit.over_any / n,
                "limit_violation_max_rad_per_joint": self.limit.max_per_joint,
                "limit_violation_fraction_per_joint": [c / n for c in self.limit.over_per_joint],
                "penetration_max_m": self.penetration_max,
                "penetration_max_geoms": self.penetration_max_geoms,
                "robot_table_penetration_max_m": self.robot_table_penetration_max,
                "robot_table_force_max_n": self.robot_table_force_max,
                "robot_table_contact_fraction": self.robot_table_contact_steps / n,
                "limits": {"speed_rad_s": list(SPEED_LIMITS), "torque_n_m": list(TORQUE_LIMITS),
                           "limit_tolerance_rad": LIMIT_TOLERANCE,
                           "torque": "qfrc_actuator + qfrc_applied",
                           "torque_with_gravity": "+ qfrc_gravcomp where it is not in qfrc_actuator"}}
        return out


class _Probe:
    """Steps the physics one step at a time, keeping what each step starts from and computes in buffers of one
    control step's K steps; `flush` reduces them into running maxima and counts. The work per physics step is
    a few array copies: it runs 500 times per simulated second, beside an mj_step of 20-30 us."""

    def __init__(self, env: ManipulationEnv) -> None:
        m = env.model
        self.model, self.data, self.dofs, self.qadr = m, env.data, env.arm_dofs, env.arm_qpos
        joints = [m.joint(j).id for j in ARM_JOINTS]
        limited = m.jnt_limited[joints].astype(bool)
        self.lo = np.where(limited, m.jnt_range[joints, 0], -np.inf)
        self.hi = np.where(limited, m.jnt_range[joints, 1], np.inf)
        # gravity compensation routed through the actuators (actuatorgravcomp) is in qfrc_actuator already
        self.gravity_apart = m.jnt_actgravcomp[joints] == 0
        robot = np.isin(m.geom_bodyid, [m.body(b).id for b in ROBOT_BODIES])
        table = np.arange(m.ngeom) == m.geom(TABLE_GEOM).id
        self.robot_table = np.outer(robot, table) | np.outer(table, robot)  # [ngeom, ngeom] pair lookup
        K = env.n_substeps
        self.qpos, self.qvel = np.zeros((K, m.nq)), np.zeros((K, m.nv))
        self.tau, self.gravity = np.zeros((K, m.nv)), np.zeros((K, m.nv))
        self.ncon = np.zeros(K, dtype=np.int64)
        # contact distances and geoms, row k valid up to ncon[k]; grown on demand
        self.dist, self.geoms = np.zeros((K, 16)), np.zeros((K, 2, 16), dtype=np.int32)
        self.robot_table_force = np.zeros(K)  # N, -1: no robot-table contact in that step
        self._force = np.zeros(6)
        # views into MjData's fixed buffers, fetched once: each attribute access builds a new array object
        d = env.data
        self._qpos, self._qvel, self._qfrc_actuator = d.qpos, d.qvel, d.qfrc_actuator
        self._qfrc_applied, self._qfrc_gravcomp = d.qfrc_applied, d.qfrc_gravcomp
        # running [4 channels, 7 joints] maxima and counts, in CHANNELS order
        self.max = np.zeros((len(CHANNELS), len(ARM_JOINTS)))
        self.over = np.zeros((len(CHANNELS), len(ARM_JOINTS)), dtype=np.int64)
        self.over_any = np.zeros(len(CHANNELS), dtype=np.int64)
        self.thresholds = np.array([1.0, 1.0, 1.0, LIMIT_TOLERANCE])[:, None, None]
        self.out = PhysicalValidity(num_demos=1)

    def step(self, k: int) -> None:
        """One physics step, sampled as step k of the control step."""
        d = self.data
        np.copyto(self.qpos[k], self._qpos)
        np.copyto(self.qvel[k], self._qvel)
        mujoco.mj_step(self.model, d)
        # mj_step leaves the forces and contacts it computed at the state the step started from
        np.add(self._qfrc_actuator, self._qfrc_applied, out=self.tau[k])
        np.copyto(self.gravity[k], self._qfrc_gravcomp)
        n = self.ncon[k] = d.ncon
        self.robot_table_force[k] = -1.0
        if n:
            c = d.contact  # the step's contact list, ncon long
            if n > self.dist.shape[1]:
                self.dist, self.geoms = np.zeros((len(self.dist), 2 * n)), np.zeros((len(self.dist), 2, 2 * n),
                                                                                     dtype=np.int32)
            dist, g1, g2 = c.dist, c.geom1, c.geom2
            self.dist[k, :n] = dist
            self.geoms[k, 0, :n] = g1
            self.geoms[k, 1, :n] = g2
            pairs = self.robot_table[g1, g2]
            if np.count_nonzero(pairs):  # rare: the robot touches the table
                self._robot_table(k, pairs, dist)

    def _robot_table(self, k: int, pairs: np.ndarray, dist: np.ndarray) -> None:
        total = 0.0
        for i in np.flatnonzero(pairs):
            mujoco.mj_contactForce(self.model, self.data, int(i), self._force)
            total += self._force[0]  # normal component, in the contact frame
        self.robot_table_force[k] = total
        out = self.out
        out.robot_table_penetration_max = max(out.robot_table_penetration_max, -float(dist[pairs].min()))

    def flush(self) -> None:
        """Account the buffered control step."""
        q, tau = self.qpos[:, self.qadr], self.tau[:, self.dofs]
        with_gravity = tau + np.where(self.gravity_apart, self.gravity[:, self.dofs], 0.0)
        values = np.stack([np.abs(self.qvel[:, self.dofs]) / SPEED_LIMITS, np.abs(tau) / TORQUE_LIMITS,
                           np.abs(with_gravity) / TORQUE_LIMITS,
                           np.maximum(np.maximum(self.lo - q, q - self.hi), 0.0)])  # [4, K, 7]
        over = values > self.thresholds
        np.maximum(self.max, values.max(axis=1), out=self.max)
        self.over += over.sum(axis=1)
        self.over_any += over.any(axis=2).sum(axis=1)
        out = self.out
        out.num_steps += len(values[0])
        depth = np.where(np.arange(self.dist.shape[1]) < self.ncon[:, None], -self.dist, 0.0)
        k, i = np.unravel_index(np.argmax(depth), depth.shape)
        if depth[k, i] > out.penetration_max:
            out.penetration_max = float(depth[k, i])
            out.penetration_max_geoms = [self.model.geom(int(g)).name for g in self.geoms[k, :, i]]
        out.robot_table_force_max = max(out.robot_table_force_max, float(self.robot_table_force.max()))
        out.robot_table_contact_steps += int((self.robot_table_force >= 0).sum())

    def result(self) -> PhysicalValidity:
        for i, name in enumerate(CHANNELS):
            setattr(self.out, name, JointChannel([float(x) for x in self.max[i]], [int(x) for x in self.over[i]],
                                                 int(self.over_any[i])))
        return self.out


def measure_demo(env: ManipulationEnv, initial_state: np.ndarray, actions: np.ndarray, states: np.ndarray,
                 perturb_dir: np.ndarray | None = None, name: str = "demo") -> PhysicalValidity:
    """Re-simulate one demo in `env` and measure every physics step.

    initial_state [S], actions [T, 7], states [T, S] (the state at the start of each step, `get_state`'s layout);
    perturb_dir [2]: a dynamic scene's recorded direction. Raises DatasetError where the re-simulated state
    differs from a stored one (a file written with another model or controller).
    """
    if np.ndim(states) != 2 or states.shape[1] != env.state_size or len(states) != len(actions):
        raise DatasetError(f"{name}: states {np.shape(states)} and actions {np.shape(actions)} do not fit task "
                           f"{env.task.name!r} (states [T, {env.state_size}] and T actions): it was recorded with "
                           "another version of the model; regenerate it with this version to measure it")
    env.reset_to(initial_state, perturb_dir)
    probe, ctrl, d = _Probe(env), env.controller, env.data
    for t, action in enumerate(np.asarray(actions, dtype=np.float64)):
        state = env.get_state()
        if not np.array_equal(state, states[t]):
            raise DatasetError(
                f"{name}: re-simulating does not reproduce the stored state at step {t} (largest difference "
                f"{np.abs(state - states[t]).max():.3g}): it was recorded with another model or controller than "
                "this version's (or the simulation is not deterministic), so re-simulating would measure "
                "something else; regenerate it with this version")
        # ManipulationEnv.step, with the physics stepped one step at a time (mj_step's nstep loop is the same)
        p, R = ctrl.delta_to_target(d, action)
        ctrl.set_target(d, p, R)
        ctrl.set_gripper(d, float(action[6]))
        if env._perturb_body:  # a dynamic scene carries its object, in step_target's order
            env._perturb()
        k = 0  # the controller moves its rate-limited reference between chunks of physics steps
        for n in ctrl.advance(d, env.n_substeps, env.model.opt.timestep):
            for _ in range(n):
                probe.step(k)
                k += 1
        mujoco.mj_forward(env.model, d)  # as step_target: the next delta is taken from the refreshed pose
        env.num_steps += 1
        probe.flush()
    return probe.result()


def measure_file(path: str | Path, num_demos: int = 0) -> PhysicalValidity:
    """Measure the first `num_demos` demos (0: all) of a robomimic file written by mgtorch."""
    if num_demos < 0:
        raise ConfigError(f"--demos must be >= 0 (0: every demo), got {num_demos}")
    with _open(path) as f:
        data = _data_group(f, path)
        env_args = _load_env_args(data, path)
        if env_args.get("type") != "mgtorch" or env_args.get("env_name") not in task_names():
            raise DatasetError(
                f"{path}: env_args names environment {env_args.get('env_name')!r} of type {env_args.get('type')!r}, "
                f"not one of mgtorch's tasks {task_names()}; physical validity is measured by re-simulating in "
                "mgtorch's own environment, so only files mgtorch wrote can be measured")
        try:
            env = ManipulationEnv(**env_args.get("env_kwargs", {}))
        except (TypeError, ConfigError) as e:
            raise DatasetError(f"{path}: env_args['env_kwargs'] does not rebuild an environment ({e})") from e
        names = _sorted_demos(data)
        total = PhysicalValidity()
        for name in names[:num_demos or len(names)]:
            g = data[name]
            if "actions" not in g or "states" not in g:
                raise DatasetError(f"{path}:{g.name} lacks actions or states; regenerate the dataset")
            states = g["states"][()]
            initial = g["initial_state"][()] if "initial_state" in g else states[0]
            direction = g.attrs.get("perturb_dir")
            total.merge(measure_demo(env, initial, g["actions"][()], states, direction, f"{path}:{g.name}"))
    return total


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mgtorch.datagen.validity",
                                     description="Physical validity of the demos in a robomimic file of mgtorch's.")
    parser.add_argument("file", type=Path)
    parser.add_argument("--demos", type=int, default=0, help="measure the first N demos (default 0: all)")
    parser.add_argument("--out", type=Path, help="also write the JSON here")
    args = parser.parse_args(argv)
    try:
        report = measure_file(args.file, args.demos).report()
    except MGTorchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    text = json.dumps(report, indent=2)
    if args.out:
        tmp = args.out.with_name(args.out.name + f".tmp-{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, args.out)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
