"""Physical validity of recorded motion, measured at every 500 Hz physics step.

    python -m mgtorch.datagen.validity data/generated/stack_D0_transform/demo.hdf5 [--demos N] [--out FILE.json]

A `ValidityProbe` attached to an environment (`env.monitor`) makes its control steps run the physics one step at
a time and sees every step: the state it starts from (joint positions and speeds) and what MuJoCo computed in it
(actuator torques, contacts and their forces). Generation attaches one to each attempt and keeps the numbers of
the attempts it keeps (mgtorch/datagen/runner.py). The command line re-simulates the demos of a file instead: a
demo is restored to its first state and its actions are executed by `ManipulationEnv.act` with a probe attached;
after each control step the simulated state must equal the stored one bit for bit (a `DatasetError` otherwise),
so the numbers describe the demo in the file and nothing else, and they are those generation measured.

Every arm of the scene is measured: the single arm, or both of the two-arm scene (robot0 and robot1, whose joints
and bodies carry the prefixes `robot0_` / `robot1_`), each arm's numbers kept apart beside their combination.
What is measured against the Franka Panda's datasheet (mgtorch/datagen/validity_record.py; arm joints only, named
by `ARM_JOINTS`):
- speed: |qdot| / speed limit;
- torque: |qfrc_actuator + qfrc_applied| / torque limit. MuJoCo sums every actuator's torque on a joint (the
  Cartesian site actuators through the Jacobian, joint motors) into qfrc_actuator and clamps it there to the joint's
  `actuatorfrcrange` when the model sets one; a torque written into qfrc_applied (the null-space term, in one
  version of the controller) bypasses that clamp. Their sum is what the joint receives from the drive.
  `torque_with_gravity` adds the gravity compensation MuJoCo applies apart from the actuators (body `gravcomp`
  without the joint's `actuatorgravcomp`): a real motor holds that weight too;
- limit: radians past the joint's range (MuJoCo's joint limits are soft, so a pushed joint goes past its stop).
Contacts: the deepest penetration (-dist) over all contacts of the scene and over robot-table contacts, and the
largest total normal force (`mj_contactForce`, summed over the step's contacts) between one arm's geoms (bodies
`ROBOT_BODIES`: links, hand, fingers) and the `table` geom.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import mujoco
import numpy as np

from mgtorch.data.robomimic_format import _data_group, _load_env_args, _open, _sorted_demos
from mgtorch.datagen.validity_record import (
    CHANNELS,
    LIMIT_TOLERANCE,
    ROBOT_BODIES,
    SPEED_LIMITS,
    TABLE_FORCE_LIMIT,
    TABLE_GEOM,
    TORQUE_LIMITS,
    ArmRecord,
    JointChannel,
    PhysicalValidity,
)
from mgtorch.envs.base import ARM_JOINTS, STATE_SPEC, ManipulationEnv
from mgtorch.envs.from_file import env_from_args
from mgtorch.errors import ConfigError, DatasetError, MGTorchError

__all__ = ["LIMIT_TOLERANCE", "SPEED_LIMITS", "TABLE_FORCE_LIMIT", "TORQUE_LIMITS", "PhysicalValidity", "ValidityProbe",
           "arm_prefixes", "main", "measure_demo", "measure_file"]


def arm_prefixes(env: ManipulationEnv) -> tuple[str, ...]:
    """The name prefixes of the env's arms' joints and bodies: "" in the single-arm scene, `robot0_` and
    `robot1_` in the two-arm one (mgtorch/envs/bimanual/scene.py)."""
    arms = getattr(env, "arms", None)
    return tuple(arm.prefix for arm in arms) if arms else ("",)


class ValidityProbe:
    """A `PhysicsMonitor` (attach it as `env.monitor`) that measures every physics step it sees.

    Per step it copies what the step starts from (the integration state) and what MuJoCo computed in it
    (actuator torques, contact distances and geoms) into buffers of `CAPACITY` steps, and reduces a full buffer
    into running maxima and counts with a few array operations: four copies per step, beside an mj_step of about
    20 us. The rare steps in which a robot touches the table are stepped again from their stored state
    on a scratch MjData to read the contact forces (the step replays bit for bit), so no step pays for that
    search. Every arm of the env is measured (`arm_prefixes`). `reset` starts a new demo; `result` gives its
    measurements.
    """

    CAPACITY = 256  # physics steps per buffer (about 10 control steps)

    def __init__(self, env: ManipulationEnv) -> None:
        m, d = env.model, env.data
        self.model, self.data = m, d
        prefixes = arm_prefixes(env)
        self.arm_names = [p.rstrip("_") or "robot0" for p in prefixes]
        self.joint_names = [p + j for p in prefixes for j in ARM_JOINTS]
        joints = [m.joint(j).id for j in self.joint_names]
        self.dofs = m.jnt_dofadr[joints]
        limited = m.jnt_limited[joints].astype(bool)
        self.lo = np.where(limited, m.jnt_range[joints, 0], -np.inf)
        self.hi = np.where(limited, m.jnt_range[joints, 1], np.inf)
        # gravity compensation routed through the actuators (actuatorgravcomp) is in qfrc_actuator already
        self.gravity_apart = m.jnt_actgravcomp[joints] == 0
        arm_of_geom = np.full(m.ngeom, -1, dtype=np.int8)
        for a, p in enumerate(prefixes):
            arm_of_geom[np.isin(m.geom_bodyid, [m.body(p + b).id for b in ROBOT_BODIES])] = a
        table = m.geom(TABLE_GEOM).id
        # [ngeom, ngeom] pair lookup: the arm whose geom the pair puts against the table, else -1
        self.table_arm = np.full((m.ngeom, m.ngeom), -1, dtype=np.int8)
        self.table_arm[table, :] = self.table_arm[:, table] = arm_of_geom
        self.robot_table = self.table_arm >= 0
        # columns of the arms' joint positions and speeds in the stored states (STATE_SPEC: time, qpos, qvel, ...)
        qpos0 = mujoco.mj_stateSize(m, mujoco.mjtState.mjSTATE_TIME)
        self.q_cols, self.v_cols = qpos0 + m.jnt_qposadr[joints], qpos0 + m.nq + self.dofs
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
        self.speed_limits = np.tile(SPEED_LIMITS, len(prefixes))
        self.torque_limits = np.tile(TORQUE_LIMITS, len(prefixes))
        self.reset()

    def reset(self) -> None:
        """Forget what was measured: the next step starts a new demo."""
        self.k = 0
        J, A = len(self.joint_names), len(self.arm_names)
        # running [4 channels, J joints] maxima and counts, in CHANNELS order; steps over per channel (and arm)
        self.max = np.zeros((len(CHANNELS), J))
        self.over = np.zeros((len(CHANNELS), J), dtype=np.int64)
        self.over_any = np.zeros(len(CHANNELS), dtype=np.int64)
        self.over_any_arm = np.zeros((len(CHANNELS), A), dtype=np.int64)
        self.out = PhysicalValidity(num_demos=1, joints=list(self.joint_names),
                                    arms={name: ArmRecord() for name in self.arm_names})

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
        K = self.k
        if K == 0:
            return
        tau = self.tau[:K, self.dofs]
        with_gravity = tau if self.gravity is None else \
            tau + np.where(self.gravity_apart, self.gravity[:K, self.dofs], 0.0)
        self._account_joints(self.states[:K, self.q_cols], self.states[:K, self.v_cols], tau, with_gravity)
        self._account_contacts(K)
        self.k = 0

    def _account_joints(self, q: np.ndarray, qvel: np.ndarray, tau: np.ndarray, with_gravity: np.ndarray) -> None:
        """Account K steps' arm joint positions, speeds and torques (without and with gravity compensation
        applied apart), each [K, J]."""
        K, out, A = len(q), self.out, len(self.arm_names)
        values = np.stack([np.abs(qvel) / self.speed_limits, np.abs(tau) / self.torque_limits,
                           np.abs(with_gravity) / self.torque_limits,
                           np.maximum(np.maximum(self.lo - q, q - self.hi), 0.0)])  # [4, K, J]
        over = values > self.thresholds
        np.maximum(self.max, values.max(axis=1), out=self.max)
        self.over += over.sum(axis=1)
        self.over_any += over.any(axis=2).sum(axis=1)
        self.over_any_arm += over.reshape(len(CHANNELS), K, A, -1).any(axis=3).sum(axis=1)
        out.num_steps += K

    def _account_contacts(self, K: int) -> None:
        """Account the contacts of the K buffered steps: penetration, robot-table contacts and their forces."""
        out = self.out
        valid = np.arange(self.width) < self.ncon[:K, None]  # [K, width]
        depth = np.where(valid, -self.dist[:K], 0.0)
        k, i = np.unravel_index(np.argmax(depth), depth.shape)  # the earliest of the deepest
        if depth[k, i] > out.penetration_max:
            out.penetration_max = float(depth[k, i])
            out.penetration_max_geoms = [self.model.geom(int(g)).name for g in self.geoms[k, i]]
        arm = np.where(valid, self.table_arm[self.geoms[:K, :, 0], self.geoms[:K, :, 1]], -1)  # [K, width]
        for k in np.flatnonzero((arm >= 0).any(axis=1)):  # rare: a robot touches the table
            forces = self._table_forces(k, arm[k])
            for a in np.unique(arm[k][arm[k] >= 0]):
                rec = out.arms[self.arm_names[a]]
                rec.table_force_max = max(rec.table_force_max, float(forces[a]))
                rec.table_penetration_max = max(rec.table_penetration_max, -float(self.dist[k][arm[k] == a].min()))
                rec.table_contact_steps += 1
            out.robot_table_force_max = max(out.robot_table_force_max, float(forces.max()))
            out.robot_table_penetration_max = max(out.robot_table_penetration_max,
                                                  -float(self.dist[k][arm[k] >= 0].min()))
            out.robot_table_contact_steps += 1

    def _table_forces(self, k: int, arm: np.ndarray) -> np.ndarray:
        """N [arms]: the normal force summed over buffered step k's contacts of each arm with the table (`arm`
        [width]: the arm of each contact's robot-table pair, else -1)."""
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, self._scratch, self.states[k], STATE_SPEC)
        mujoco.mj_step(self.model, self._scratch)  # the same step: its contacts and forces, in the same order
        total = np.zeros(len(self.arm_names))
        for i in np.flatnonzero(arm >= 0):
            mujoco.mj_contactForce(self.model, self._scratch, int(i), self._force)
            total[arm[i]] += self._force[0]  # normal component, in the contact frame
        return total

    def result(self) -> PhysicalValidity:
        """The measurements of the steps seen since `reset`."""
        self._flush()
        for i, name in enumerate(CHANNELS):
            setattr(self.out, name, JointChannel([float(x) for x in self.max[i]], [int(x) for x in self.over[i]],
                                                 int(self.over_any[i])))
        for a, name in enumerate(self.arm_names):
            self.out.arms[name].over_any = [int(x) for x in self.over_any_arm[:, a]]
        return self.out


def measure_demo(env: ManipulationEnv, initial_state: np.ndarray, actions: np.ndarray, states: np.ndarray,
                 perturb_dir: np.ndarray | None = None, name: str = "demo") -> PhysicalValidity:
    """Re-simulate one demo in `env` and measure every physics step.

    initial_state [S], actions [T, 7 per arm] (a two-arm env: robot0's 7, then robot1's), states [T, S] (the state
    at the start of each step, `get_state`'s layout); perturb_dir [2]: a dynamic scene's recorded direction.
    Raises DatasetError where the re-simulated state differs from a stored one (a file written with another model
    or controller).
    """
    action_dim = 7 * len(arm_prefixes(env))
    if np.ndim(states) != 2 or states.shape[1] != env.state_size or np.shape(actions) != (len(states), action_dim):
        raise DatasetError(f"{name}: states {np.shape(states)} and actions {np.shape(actions)} do not fit task "
                           f"{env.task.name!r} (states [T, {env.state_size}] and actions [T, {action_dim}]): it was "
                           "recorded with another version of the model; regenerate it with this version to measure "
                           "it")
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
    """Measure the first `num_demos` demos (0: all) of a robomimic file written by mgtorch (one arm or two)."""
    if num_demos < 0:
        raise ConfigError(f"--demos must be >= 0 (0: every demo), got {num_demos}")
    with _open(path) as f:
        data = _data_group(f, path)
        # a single-arm or a two-arm file's env; no cameras: measuring renders nothing (and needs no GL)
        env = env_from_args(_load_env_args(data, path), str(path), "re-simulated to measure them", cameras=())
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
