"""Physical validity of recorded motion, measured at every 500 Hz physics step.

    python -m mgtorch.datagen.validity data/generated/stack_D0_transform/demo.hdf5 [--demos N] [--out FILE.json]

A `ValidityProbe` attached to an environment (`env.monitor`) makes its control steps run the physics one step at
a time and sees every step: the state it starts from (joint positions and speeds) and what MuJoCo computed in it
(actuator torques, contacts and their forces). Generation attaches one to each attempt and keeps the numbers of
the attempts it keeps (mgtorch/datagen/runner.py). The command line re-simulates the demos of a file instead: a
demo is restored to its first state and its actions are executed by `ManipulationEnv.act` with a probe attached;
after each control step the simulated state must equal the stored one bit for bit (a `DatasetError` otherwise),
so the numbers describe the demo in the file and nothing else, and they are those generation measured.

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
from mgtorch.envs.base import ARM_JOINTS, STATE_SPEC, ManipulationEnv
from mgtorch.envs.from_file import env_from_args
from mgtorch.errors import ConfigError, DatasetError, MGTorchError

# Franka Emika Panda datasheet, joints 1-7
SPEED_LIMITS = (2.175, 2.175, 2.175, 2.175, 2.61, 2.61, 2.61)  # rad/s
TORQUE_LIMITS = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)  # N m
LIMIT_TOLERANCE = 1e-3  # rad past a joint's range that counts a step as violating it
# N: the largest total normal force the robot may press into the table with (summed over one physics step's
# robot-table contacts). A pad jammed against the table harder than this is a collision a real arm's contact
# reflex stops, not part of a demonstration
TABLE_FORCE_LIMIT = 100.0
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

    def limits_exceeded(self) -> list[str]:
        """Which limits the measured motion went past at some physics step: Franka's "speed", "torque" (the
        drive's, gravity compensation aside) and "joint_range" (more than LIMIT_TOLERANCE past a stop), and
        "table_force" (the robot pressing into the table with more than TABLE_FORCE_LIMIT)."""
        exceeded = [name for name, channel in (("speed", self.speed), ("torque", self.torque),
                                               ("joint_range", self.limit)) if channel.over_any > 0]
        return exceeded + (["table_force"] if self.robot_table_force_max > TABLE_FORCE_LIMIT else [])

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
                           "limit_tolerance_rad": LIMIT_TOLERANCE, "robot_table_force_n": TABLE_FORCE_LIMIT,
                           "torque": "qfrc_actuator + qfrc_applied",
                           "torque_with_gravity": "+ qfrc_gravcomp where it is not in qfrc_actuator"}}
        return out


class ValidityProbe:
    """A `PhysicsMonitor` (attach it as `env.monitor`) that measures every physics step it sees.

    Per step it copies what the step starts from (the integration state) and what MuJoCo computed in it
    (actuator torques, contact distances and geoms) into buffers of `CAPACITY` steps, and reduces a full buffer
    into running maxima and counts with a few array operations: four copies per step, beside an mj_step of about
    20 us. The rare steps in which the robot touches the table are stepped again from their stored state
    on a scratch MjData to read the contact forces (the step replays bit for bit), so no step pays for that
    search. `reset` starts a new demo; `result` gives its measurements.
    """

    CAPACITY = 256  # physics steps per buffer (about 10 control steps)

    def __init__(self, env: ManipulationEnv) -> None:
        m, d = env.model, env.data
        self.model, self.data, self.dofs = m, d, env.arm_dofs
        joints = [m.joint(j).id for j in ARM_JOINTS]
        limited = m.jnt_limited[joints].astype(bool)
        self.lo = np.where(limited, m.jnt_range[joints, 0], -np.inf)
        self.hi = np.where(limited, m.jnt_range[joints, 1], np.inf)
        # gravity compensation routed through the actuators (actuatorgravcomp) is in qfrc_actuator already
        self.gravity_apart = m.jnt_actgravcomp[joints] == 0
        robot = np.isin(m.geom_bodyid, [m.body(b).id for b in ROBOT_BODIES])
        table = np.arange(m.ngeom) == m.geom(TABLE_GEOM).id
        self.robot_table = np.outer(robot, table) | np.outer(table, robot)  # [ngeom, ngeom] pair lookup
        # columns of the arm's joint positions and speeds in the stored states (STATE_SPEC: time, qpos, qvel, ...)
        qpos0 = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self.q_cols, self.v_cols = qpos0 + env.arm_qpos, qpos0 + m.nq + env.arm_dofs
        n = self.CAPACITY
        self.states = np.zeros((n, env.state_size))
        self.tau = np.zeros((n, m.nv))
        self.gravity = np.zeros((n, m.nv)) if self.gravity_apart.any() else None  # else not needed
        self.ncon = np.zeros(n, dtype=np.int64)
        # contact distances and geom pairs, row k valid up to ncon[k]; widened on demand
        self.width = 32
        self.dist, self.geoms = np.zeros((n, self.width)), np.zeros((n, self.width, 2), dtype=np.int32)
        self._scratch: mujoco.MjData | None = None
        self._force = np.zeros(6)
        # views into MjData's fixed buffers, fetched once: each attribute access builds a new array object
        self._qfrc_actuator, self._qfrc_applied, self._qfrc_gravcomp = d.qfrc_actuator, d.qfrc_applied, d.qfrc_gravcomp
        self.thresholds = np.array([1.0, 1.0, 1.0, LIMIT_TOLERANCE])[:, None, None]
        self.reset()

    def reset(self) -> None:
        """Forget what was measured: the next step starts a new demo."""
        self.k = 0
        # running [4 channels, 7 joints] maxima and counts, in CHANNELS order
        self.max = np.zeros((len(CHANNELS), len(ARM_JOINTS)))
        self.over = np.zeros((len(CHANNELS), len(ARM_JOINTS)), dtype=np.int64)
        self.over_any = np.zeros(len(CHANNELS), dtype=np.int64)
        self.out = PhysicalValidity(num_demos=1)

    def run_steps(self, n: int) -> None:
        m, d, spec = self.model, self.data, STATE_SPEC
        qfrc_actuator, qfrc_applied, qfrc_gravcomp = self._qfrc_actuator, self._qfrc_applied, self._qfrc_gravcomp
        for _ in range(n):
            k = self.k
            mujoco.mj_getState(m, d, self.states[k], spec)
            mujoco.mj_step(m, d)
            # mj_step leaves the forces and contacts it computed at the state the step started from
            np.add(qfrc_actuator, qfrc_applied, out=self.tau[k])
            if self.gravity is not None:
                np.copyto(self.gravity[k], qfrc_gravcomp)
            ncon = self.ncon[k] = d.ncon
            if ncon:
                if ncon > self.width:
                    self._widen(ncon)
                c = d.contact  # the step's contact list, ncon long
                self.dist[k, :ncon] = c.dist
                self.geoms[k, :ncon] = c.geom
            self.k = k + 1
            if self.k == self.CAPACITY:
                self._flush()

    def _widen(self, n: int) -> None:
        w = max(2 * self.width, n)
        dist, geoms = np.zeros((self.CAPACITY, w)), np.zeros((self.CAPACITY, w, 2), dtype=np.int32)
        dist[:, :self.width], geoms[:, :self.width] = self.dist, self.geoms
        self.dist, self.geoms, self.width = dist, geoms, w

    def _flush(self) -> None:
        """Account the buffered steps."""
        K, out = self.k, self.out
        if K == 0:
            return
        q, qvel, tau = self.states[:K, self.q_cols], self.states[:K, self.v_cols], self.tau[:K, self.dofs]
        with_gravity = tau if self.gravity is None else \
            tau + np.where(self.gravity_apart, self.gravity[:K, self.dofs], 0.0)
        values = np.stack([np.abs(qvel) / SPEED_LIMITS, np.abs(tau) / TORQUE_LIMITS,
                           np.abs(with_gravity) / TORQUE_LIMITS,
                           np.maximum(np.maximum(self.lo - q, q - self.hi), 0.0)])  # [4, K, 7]
        over = values > self.thresholds
        np.maximum(self.max, values.max(axis=1), out=self.max)
        self.over += over.sum(axis=1)
        self.over_any += over.any(axis=2).sum(axis=1)
        out.num_steps += K
        self._account_contacts(K)
        self.k = 0

    def _account_contacts(self, K: int) -> None:
        """Account the contacts of the K buffered steps: penetration, robot-table contacts and their forces."""
        out = self.out
        valid = np.arange(self.width) < self.ncon[:K, None]  # [K, width]
        depth = np.where(valid, -self.dist[:K], 0.0)
        k, i = np.unravel_index(np.argmax(depth), depth.shape)  # the earliest of the deepest
        if depth[k, i] > out.penetration_max:
            out.penetration_max = float(depth[k, i])
            out.penetration_max_geoms = [self.model.geom(int(g)).name for g in self.geoms[k, i]]
        pairs = self.robot_table[self.geoms[:K, :, 0], self.geoms[:K, :, 1]] & valid
        for k in np.flatnonzero(pairs.any(axis=1)):  # rare: the robot touches the table
            out.robot_table_force_max = max(out.robot_table_force_max, self._table_force(k, pairs[k]))
            out.robot_table_penetration_max = max(out.robot_table_penetration_max,
                                                  -float(self.dist[k][pairs[k]].min()))
            out.robot_table_contact_steps += 1

    def _table_force(self, k: int, pairs: np.ndarray) -> float:
        """N, the normal force summed over buffered step k's robot-table contacts (`pairs` [width])."""
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, self._scratch, self.states[k], STATE_SPEC)
        mujoco.mj_step(self.model, self._scratch)  # the same step: its contacts and forces, in the same order
        total = 0.0
        for i in np.flatnonzero(pairs):
            mujoco.mj_contactForce(self.model, self._scratch, int(i), self._force)
            total += self._force[0]  # normal component, in the contact frame
        return total

    def result(self) -> PhysicalValidity:
        """The measurements of the steps seen since `reset`."""
        self._flush()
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
    from mgtorch.datagen.validity_rollout import make_probe  # it builds on this module

    env.reset_to(initial_state, perturb_dir)
    probe = make_probe(env)
    env.monitor = probe  # the env's own control step, with the physics stepped one step at a time
    try:
        for t, action in enumerate(np.asarray(actions, dtype=np.float64)):
            state = env.get_state()
            if not np.array_equal(state, states[t]):
                raise DatasetError(
                    f"{name}: re-simulating does not reproduce the stored state at step {t} (largest difference "
                    f"{np.abs(state - states[t]).max():.3g}): it was recorded with another model or controller than "
                    "this version's (or the simulation is not deterministic), so re-simulating would measure "
                    "something else; regenerate it with this version")
            env.act(action)
    finally:
        env.monitor = None
    return probe.result()


def measure_file(path: str | Path, num_demos: int = 0) -> PhysicalValidity:
    """Measure the first `num_demos` demos (0: all) of a robomimic file written by mgtorch."""
    if num_demos < 0:
        raise ConfigError(f"--demos must be >= 0 (0: every demo), got {num_demos}")
    with _open(path) as f:
        data = _data_group(f, path)
        # no cameras: measuring renders nothing (and needs no GL)
        env_args = _load_env_args(data, path)
        if env_args.get("type") == "mgtorch_bimanual":
            raise DatasetError(f"{path}: a two-arm file; physical validity is measured for single-arm tasks only "
                               f"(both arms' torques are clamped by MuJoCo, docs/bimanual.md)")
        env = env_from_args(env_args, str(path), "re-simulated to measure them", cameras=())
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
