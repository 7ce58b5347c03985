"""The validity probe with a control step's physics run in C: `mujoco.rollout` steps MuJoCo n times in one call.

`ValidityProbe` (mgtorch/datagen/validity.py) sees every physics step from Python: one `mj_getState`, one
`mj_step` and a few copies per step, about as much Python time as the step's physics. `RolloutValidityProbe`
measures the same quantities from what one `rollout` call returns for a chunk of steps: the state after each step
(joint positions and speeds) and the model's validity sensors (mgtorch/envs/sensors.py: each arm joint's actuator
torque, the deepest contact of the step, the deepest robot-table contact and whether there is one). The physics is
the same: rollout calls `mj_step` on the environment's own MjData from the same state, and leaves it where the
loop would (tests/test_validity_rollout.py checks states and measurements against `ValidityProbe` bit for bit).

What the sensors do not give is found by stepping again, on a scratch MjData, from the start of the chunk: the
two geoms of a new deepest penetration, and the normal forces of steps in which the robot touches the table
(rare, as in `ValidityProbe`, which re-steps those too).
"""

from __future__ import annotations

import bisect

import mujoco
import numpy as np
from mujoco import rollout

from mgtorch.datagen.validity import ValidityProbe
from mgtorch.datagen.validity_record import PhysicalValidity
from mgtorch.envs.base import ARM_JOINTS, STATE_SPEC, ManipulationEnv
from mgtorch.envs.sensors import sensor_columns

FULL = mujoco.mjtState.mjSTATE_FULLPHYSICS
# what rollout's steps take from outside the physics state: the controls, the controller's reference (mocap) and
# any applied forces, constant over a chunk
CONTROL_SPEC = (mujoco.mjtState.mjSTATE_CTRL | mujoco.mjtState.mjSTATE_MOCAP_POS | mujoco.mjtState.mjSTATE_MOCAP_QUAT
                | mujoco.mjtState.mjSTATE_QFRC_APPLIED | mujoco.mjtState.mjSTATE_XFRC_APPLIED)


def make_probe(env: ManipulationEnv) -> ValidityProbe:
    """The fastest probe the environment's model supports: `RolloutValidityProbe` where it has the validity
    sensors and no gravity compensation outside its actuators, else `ValidityProbe`."""
    probe = RolloutValidityProbe(env) if RolloutValidityProbe.supports(env) else ValidityProbe(env)
    return probe


class RolloutValidityProbe(ValidityProbe):
    """A `ValidityProbe` whose `run_steps` runs the physics in one `mujoco.rollout` call (see the module doc)."""

    @staticmethod
    def supports(env: ManipulationEnv) -> bool:
        m = env.model
        if sensor_columns(m, ARM_JOINTS) is None:  # a model built without them (the two-arm scene's)
            return False
        return not (m.jnt_actgravcomp[[m.joint(j).id for j in ARM_JOINTS]] == 0).any()

    def __init__(self, env: ManipulationEnv) -> None:
        super().__init__(env)
        m, n = self.model, self.CAPACITY
        cols = sensor_columns(m, ARM_JOINTS)
        if cols is None or self.gravity is not None:
            raise ValueError("RolloutValidityProbe needs the validity sensors and gravity compensation through the "
                             "actuators; use make_probe(env)")
        self.tau_cols, self.any_cols, self.table_cols = cols["tau"], cols["any"], cols["table"]
        self._rollout = rollout.Rollout(nthread=0)  # runs on the calling thread
        self._models, self._datas = [m], [self.data]  # the env's own MjData: the rollout steps it
        # The rollout reads and writes these buffers in place (views of one step range each, all C-contiguous):
        # row k of `_full` is the physics state buffered step k starts from, and the rollout writes each step's
        # end into the next row, so no step's state is copied again; `_control` holds each step's controls (a
        # chunk's, repeated); `_sensors` each step's sensor values. Time, qpos and qvel lead both FULLPHYSICS and
        # the stored states, so `q_cols` and `v_cols` index either.
        self._full = np.zeros((1, n + 1, mujoco.mj_stateSize(m, FULL)))
        self._control = np.zeros((1, n, mujoco.mj_stateSize(m, CONTROL_SPEC)))
        self._sensors = np.zeros((1, n, m.nsensordata))
        self._warmstart = np.zeros((1, m.nv))
        # qfrc_applied follows ctrl in a CONTROL_SPEC vector (mj_getState orders components by their mjtState bit)
        self.applied_cols = m.nu + self.dofs
        self._chunk_start = np.zeros((n, env.state_size))  # per chunk: its start (STATE_SPEC), to step again from

    def run_steps(self, n: int) -> None:
        if n > self.CAPACITY:
            for start in range(0, n, self.CAPACITY):
                self.run_steps(min(self.CAPACITY, n - start))
            return
        if self.k + n > self.CAPACITY:
            self._flush()
        m, d, k, full, control = self.model, self.data, self.k, self._full, self._control
        mujoco.mj_getState(m, d, self._chunk_start[len(self.chunk_k)], STATE_SPEC)
        mujoco.mj_getState(m, d, full[0, k], FULL)
        mujoco.mj_getState(m, d, control[0, k], CONTROL_SPEC)
        control[0, k + 1:k + n] = control[0, k]
        self._warmstart[0] = d.qacc_warmstart
        self._rollout.rollout(self._models, self._datas, full[:, k], control[:, k:k + n], control_spec=CONTROL_SPEC,
                              skip_checks=True, nstep=n, initial_warmstart=self._warmstart,
                              state=full[:, k + 1:k + 1 + n], sensordata=self._sensors[:, k:k + n])
        self.chunk_k.append(k)
        self.k = k + n

    def _flush(self) -> None:
        K = self.k
        if K == 0:
            return
        full = self._full[0, :K]
        tau = self._sensors[0][:K, self.tau_cols] + self._control[0][:K, self.applied_cols]
        self._account_joints(full[:, self.q_cols], full[:, self.v_cols], tau, tau)  # gravity: in the actuators
        self._account_contacts(K)
        self.k = 0
        self.chunk_k = []
        self._scratch_at = None  # the chunk indices restart

    def _chunk_of(self, k: int) -> tuple[np.ndarray, int, int]:
        """The start state of buffered step k's chunk, k's offset in it and the chunk's index."""
        c = bisect.bisect_right(self.chunk_k, k) - 1
        return self._chunk_start[c], k - self.chunk_k[c], c

    def _account_contacts(self, K: int) -> None:
        out, sensors = self.out, self._sensors[0, :K]
        depth = np.where(sensors[:, self.any_cols[0]] > 0, -sensors[:, self.any_cols[1]], 0.0)
        k = int(np.argmax(depth))  # the earliest of the deepest
        if depth[k] > out.penetration_max:
            out.penetration_max = float(depth[k])
            # its geoms are looked up once, when the result is asked for (deeper ones may follow); the chunk
            # start is copied because the buffer is reused
            start, offset, _ = self._chunk_of(k)
            self._deepest = (start.copy(), offset)
        table = sensors[:, self.table_cols]
        for k in np.flatnonzero(table[:, 0] > 0):  # rare: the robot touches the table
            d = self._replay(*self._chunk_of(int(k)))  # in step order: a chunk's later steps go on from earlier ones
            total = 0.0
            for i in range(d.ncon):
                g1, g2 = d.contact.geom[i]
                if self.robot_table[g1, g2]:
                    mujoco.mj_contactForce(self.model, d, i, self._force)
                    total += self._force[0]  # normal component, in the contact frame
            depth = -float(table[k, 1])
            rec = out.arms[self.arm_names[0]]  # the one arm's record, as the whole scene's
            rec.table_force_max = max(rec.table_force_max, total)
            rec.table_penetration_max = max(rec.table_penetration_max, depth)
            rec.table_contact_steps += 1
            out.robot_table_force_max = max(out.robot_table_force_max, total)
            out.robot_table_penetration_max = max(out.robot_table_penetration_max, depth)
            out.robot_table_contact_steps += 1

    def reset(self) -> None:
        super().reset()
        self.chunk_k: list[int] = []  # the buffered step each chunk of the buffer starts at
        self._scratch_at: tuple[int, int] | None = None  # (chunk, offset) the scratch MjData has stepped to
        self._deepest: tuple[np.ndarray, int] | None = None  # the deepest contact's chunk start and step in it

    def result(self) -> PhysicalValidity:
        out = super().result()
        if self._deepest is not None:
            d = self._replay(*self._deepest)
            i = int(np.argmin(d.contact.dist[:d.ncon]))  # the earliest contact of that depth, as ValidityProbe
            out.penetration_max_geoms = [self.model.geom(int(g)).name for g in d.contact.geom[i]]
            self._deepest = None
        return out

    def _replay(self, start: np.ndarray, offset: int, chunk: int | None = None) -> mujoco.MjData:
        """A scratch MjData that has run the steps of a chunk from its `start` up to and including the step at
        `offset`: its contacts and forces are that step's. Given the buffered `chunk`'s index, a scratch already
        inside that chunk goes on from where it is (the same steps: mj_step's nstep is a loop)."""
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        at = self._scratch_at
        if chunk is not None and at is not None and at[0] == chunk and at[1] < offset:
            mujoco.mj_step(self.model, self._scratch, nstep=offset - at[1])
        else:
            mujoco.mj_setState(self.model, self._scratch, start, STATE_SPEC)
            mujoco.mj_step(self.model, self._scratch, nstep=offset + 1)
        self._scratch_at = None if chunk is None else (chunk, offset)
        return self._scratch
