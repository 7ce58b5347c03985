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
        self._full0 = np.zeros((1, mujoco.mj_stateSize(m, FULL)))
        self._control = np.zeros(mujoco.mj_stateSize(m, CONTROL_SPEC))
        self._warmstart = np.zeros((1, m.nv))
        self._nqv = 1 + m.nq + m.nv  # time, qpos, qvel: the same columns in FULLPHYSICS and the stored states
        self._out: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}  # chunk length -> rollout buffers
        # per buffered step: its contact sensors, and which chunk it is in at which offset; per chunk, its start
        self.contact_any = np.zeros((n, 2))  # (number of contacts, smallest distance)
        self.contact_table = np.zeros((n, 2))
        self.chunk_of = np.zeros(n, dtype=np.int64)
        self.offset = np.zeros(n, dtype=np.int64)
        self.chunk_states: list[np.ndarray] = []

    def _buffers(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if n not in self._out:
            m = self.model
            self._out[n] = (np.zeros((1, n, self._control.size)), np.zeros((1, n, self._full0.shape[1])),
                            np.zeros((1, n, m.nsensordata)))
        return self._out[n]

    def run_steps(self, n: int) -> None:
        if n > self.CAPACITY:
            for start in range(0, n, self.CAPACITY):
                self.run_steps(min(self.CAPACITY, n - start))
            return
        if self.k + n > self.CAPACITY:
            self._flush()
        m, d, k = self.model, self.data, self.k
        start = np.empty(self.states.shape[1])
        mujoco.mj_getState(m, d, start, STATE_SPEC)  # for stepping again from here (it holds the warm start)
        mujoco.mj_getState(m, d, self._full0[0], FULL)
        mujoco.mj_getState(m, d, self._control, CONTROL_SPEC)
        self._warmstart[0] = d.qacc_warmstart
        control, state, sensordata = self._buffers(n)
        control[0] = self._control
        self._rollout.rollout(self._models, self._datas, self._full0, control, control_spec=CONTROL_SPEC,
                              skip_checks=True, nstep=n, initial_warmstart=self._warmstart, state=state,
                              sensordata=sensordata)
        nqv, rows = self._nqv, slice(k, k + n)
        self.states[k, :nqv] = self._full0[0, :nqv]  # each step's start: the chunk's, then the previous step's end
        self.states[k + 1:k + n, :nqv] = state[0, :n - 1, :nqv]
        self.tau[rows, self.dofs] = sensordata[0][:, self.tau_cols] + d.qfrc_applied[self.dofs]
        self.contact_any[rows] = sensordata[0][:, self.any_cols]
        self.contact_table[rows] = sensordata[0][:, self.table_cols]
        self.chunk_of[rows] = len(self.chunk_states)
        self.offset[rows] = np.arange(n)
        self.chunk_states.append(start)
        self.k = k + n

    def _flush(self) -> None:
        super()._flush()
        self.chunk_states = []

    def _account_contacts(self, K: int) -> None:
        out = self.out
        depth = np.where(self.contact_any[:K, 0] > 0, -self.contact_any[:K, 1], 0.0)
        k = int(np.argmax(depth))  # the earliest of the deepest
        if depth[k] > out.penetration_max:
            out.penetration_max = float(depth[k])
            # its geoms are looked up once, when the result is asked for (deeper ones may follow)
            self._deepest = (self.chunk_states[self.chunk_of[k]], int(self.offset[k]))
        for k in np.flatnonzero(self.contact_table[:K, 0] > 0):  # rare: the robot touches the table
            d = self._replay(self.chunk_states[self.chunk_of[k]], int(self.offset[k]))
            total = 0.0
            for i in range(d.ncon):
                g1, g2 = d.contact.geom[i]
                if self.robot_table[g1, g2]:
                    mujoco.mj_contactForce(self.model, d, i, self._force)
                    total += self._force[0]  # normal component, in the contact frame
            depth = -float(self.contact_table[k, 1])
            rec = out.arms[self.arm_names[0]]  # the one arm's record, as the whole scene's
            rec.table_force_max = max(rec.table_force_max, total)
            rec.table_penetration_max = max(rec.table_penetration_max, depth)
            rec.table_contact_steps += 1
            out.robot_table_force_max = max(out.robot_table_force_max, total)
            out.robot_table_penetration_max = max(out.robot_table_penetration_max, depth)
            out.robot_table_contact_steps += 1

    def reset(self) -> None:
        super().reset()
        self._deepest: tuple[np.ndarray, int] | None = None  # the deepest contact's chunk start and step in it

    def result(self) -> PhysicalValidity:
        out = super().result()
        if self._deepest is not None:
            d = self._replay(*self._deepest)
            i = int(np.argmin(d.contact.dist[:d.ncon]))  # the earliest contact of that depth, as ValidityProbe
            out.penetration_max_geoms = [self.model.geom(int(g)).name for g in d.contact.geom[i]]
            self._deepest = None
        return out

    def _replay(self, start: np.ndarray, offset: int) -> mujoco.MjData:
        """A scratch MjData that has run the steps of a chunk from its `start` up to and including the step at
        `offset`: its contacts and forces are that step's."""
        if self._scratch is None:
            self._scratch = mujoco.MjData(self.model)
        mujoco.mj_setState(self.model, self._scratch, start, STATE_SPEC)
        mujoco.mj_step(self.model, self._scratch, nstep=offset + 1)
        return self._scratch
