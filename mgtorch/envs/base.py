"""The manipulation environment: one torque-driven Panda, a task's objects, 20 Hz control over 500 Hz physics.

    env = make_env("stack", variant="D0")   # mgtorch/envs/factory.py; "two_arm_lift_tray": the two-arm BimanualEnv
    obs = env.reset(seed=0)
    obs, reward, done, info = env.step(action)      # action [7] in [-1, 1]: delta pose + gripper

Observations use robomimic's low-dim key names; quaternions are (x, y, z, w) like robomimic/robosuite (MuJoCo's
own (w, x, y, z) stays inside this module). `get_state`/`set_state` cover MuJoCo's full integration state
(`mjSTATE_INTEGRATION`: time, qpos, qvel, actuation, mocap target, applied forces, warm start), so a state and
the actions that follow it replay bit-for-bit.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import mujoco
import numpy as np

from mgtorch.envs.controller import ControllerConfig, OSCController
from mgtorch.envs.registry import get_task
from mgtorch.envs.sensors import compile_with_sensors
from mgtorch.envs.task import Task
from mgtorch.errors import ConfigError, SimulationError, UnknownNameError
from mgtorch.geometry_np import make_pose, quat_hemisphere, quat_to_matrix, quat_wxyz_to_xyzw
from mgtorch.mujoco_log import ensure_mujoco_warnings_routed
from mgtorch.render.cameras import CameraRenderer, check_cameras, image_size

CONTROL_HZ = 20
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
FINGER_JOINTS = ("finger_joint1", "finger_joint2")
ROBOT_ROOT = "link0"  # the robot's base body: its subtree is the robot
TABLE_GEOM = "table"
# robosuite's Panda init_qpos: gripper above the table centre, pointing down
Q_HOME = np.array([0.0, np.pi / 16, 0.0, -np.pi / 2 - np.pi / 3, 0.0, np.pi - 0.2, np.pi / 4])
STATE_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
PERTURBATIONS = ("none", "dynamic")
SETTLE_STEPS = 50  # physics steps a reset lets the objects settle on the table for
_FINGER_SIGN = np.array([1.0, -1.0])  # robomimic's gripper_qpos: (left, -right), both positive when open
# the warning counters _check_stable reads at every control step, as plain indices (an enum index costs 2.5x)
_BADQACC, _BADQPOS, _BADQVEL = (int(w) for w in (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQPOS,
                                                  mujoco.mjtWarning.mjWARN_BADQVEL))


class PhysicsMonitor(Protocol):
    """Sees every physics step of the control steps run while it is attached (`ManipulationEnv.monitor`)."""

    def run_steps(self, n: int) -> None:
        """Run the next n physics steps, `mujoco.mj_step(model, data)` n times, looking at each: before the call
        `data` holds the state the step starts from, after it what MuJoCo computed in it (forces, contacts).
        The monitor runs the loop so that looking costs no extra Python call per step (500 a simulated second)."""


@dataclass
class EnvConfig:
    """Environment settings shared by every task."""

    task: str = "stack"
    variant: str = "D0"
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    control_hz: int = CONTROL_HZ
    home_noise: float = 0.02  # rad, std of the Gaussian noise on the home joint angles at reset (robosuite's)
    # dynamic scenes: `dynamic` carries the task's perturb_object along a straight horizontal path in a random
    # (seeded) direction at perturb_speed m per control step during control steps [start, end), while nothing
    # holds it (DynaMimicGen's public code: 2.5 mm per step during the first half of a pick)
    perturb: str = "none"
    perturb_speed: float = 0.0025
    perturb_window: tuple[int, int] = (5, 25)
    # camera observations: `observation()` adds `<camera>_image` (H, W, 3) uint8 for each camera named here, at
    # camera_size (an int for square images, or (height, width)); none by default (mgtorch/render/cameras.py)
    cameras: tuple[str, ...] = ()
    camera_size: int | tuple[int, int] = 84

    def __post_init__(self) -> None:
        if isinstance(self.controller, dict):
            self.controller = ControllerConfig(**self.controller)
        if isinstance(self.cameras, str):
            raise ConfigError(f"cameras must be a list of camera names, got the string {self.cameras!r}")
        self.cameras = tuple(str(c) for c in self.cameras)
        if len(set(self.cameras)) != len(self.cameras):
            raise ConfigError(f"cameras lists a camera twice: {list(self.cameras)}")
        h, w = image_size(self.camera_size)
        self.camera_size = h if h == w else (h, w)
        if self.control_hz <= 0:
            raise ConfigError(f"env.control_hz must be > 0, got {self.control_hz}")
        if self.home_noise < 0:
            raise ConfigError(f"env.home_noise must be >= 0, got {self.home_noise}")
        if self.perturb not in PERTURBATIONS:
            raise ConfigError(f"perturb={self.perturb!r} is unknown; choose one of {PERTURBATIONS}")
        if self.perturb_speed < 0 or not 0 <= self.perturb_window[0] <= self.perturb_window[1]:
            raise ConfigError("perturb_speed must be >= 0 and perturb_window = (start, end) with 0 <= start <= end")


class ManipulationEnv:
    """A task's scene with the Panda, its controller and the bookkeeping generation needs (`datagen_info`)."""

    action_dim = 7  # the delta action's width (BimanualEnv: 14)

    def __init__(self, cfg: EnvConfig | None = None, **overrides: object) -> None:
        ensure_mujoco_warnings_routed()  # MuJoCo's warnings never land in MUJOCO_LOG.TXT in the user's folder
        if cfg is None:
            try:
                cfg = EnvConfig(**overrides)  # type: ignore[arg-type]
            except TypeError as e:
                raise ConfigError(f"unknown environment option: {e}; valid options are "
                                  f"{list(EnvConfig.__dataclass_fields__)}") from None
        self.cfg = cfg
        self.task: Task = get_task(cfg.task, cfg.variant)
        self.variant = cfg.variant
        # sensors only read the simulation: the physics is that of the MJCF file (mgtorch/envs/sensors.py)
        self.model = compile_with_sensors(str(self.task.xml_file), ARM_JOINTS, ROBOT_ROOT, TABLE_GEOM)
        self.data = mujoco.MjData(self.model)
        m = self.model
        physics_hz = round(1.0 / m.opt.timestep)
        if physics_hz % cfg.control_hz:
            raise ConfigError(f"control_hz={cfg.control_hz} must divide the physics rate {physics_hz} Hz")
        self.n_substeps = physics_hz // cfg.control_hz
        self.controller = OSCController(m, cfg.controller, ARM_JOINTS, Q_HOME)
        self.arm_qpos, self.arm_dofs = self.controller.qpos_ids, self.controller.dof_ids  # qpos / qvel indices
        self.finger_qpos = m.jnt_qposadr[[m.joint(j).id for j in FINGER_JOINTS]]
        self.finger_dofs = m.jnt_dofadr[[m.joint(j).id for j in FINGER_JOINTS]]
        self.site_id = self.controller.site_id
        # The eef quaternion's sign reference: the site's orientation at the home joint angles (gripper down).
        home = mujoco.MjData(m)
        home.qpos[self.arm_qpos] = Q_HOME
        mujoco.mj_kinematics(m, home)
        self.eef_quat_ref = np.zeros(4)
        mujoco.mju_mat2Quat(self.eef_quat_ref, home.site_xmat[self.site_id])
        self.body_ids = {name: m.body(name).id for name in self.task.objects}
        self._body_geoms = {name: frozenset(np.flatnonzero(m.geom_bodyid == b).tolist())
                            for name, b in self.body_ids.items()}
        self.pad_geoms = (m.geom("left_pad").id, m.geom("right_pad").id)
        self.state_size = mujoco.mj_stateSize(m, STATE_SPEC)
        self.rng = np.random.default_rng(0)
        self.num_steps = 0
        self.last_target: np.ndarray = np.eye(4)
        self.last_gripper = -1.0
        self.perturb_dir = np.zeros(2)
        self._perturb_body = self.task.perturb_object if cfg.perturb == "dynamic" else ""
        self._last_quats: dict[str, np.ndarray] = {}  # see observed_quat
        self.placed_poses: dict[str, np.ndarray] = {}  # set by reset
        # MuJoCo's warning counters, a view fetched once (attribute access builds a new array each time)
        self._warnings = self.data.warning.number
        # None: mj_step runs a control step's physics steps in one call; a monitor sees them one by one
        self.monitor: PhysicsMonitor | None = None
        check_cameras(m, cfg.cameras, self.task.name)
        # one offscreen renderer for the env's life, every camera and step
        self.renderer = CameraRenderer(m, cfg.cameras, *image_size(cfg.camera_size), scene=self.task.name) \
            if cfg.cameras else None

    # --- episode -----------------------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, variant: str | None = None) -> dict[str, np.ndarray]:
        """Sample a new scene from the variant's reset distribution; `seed` makes it reproducible."""
        if variant is not None:
            if variant not in self.task.variants:
                raise UnknownNameError(f"task {self.task.name!r} has no variant {variant!r}; "
                                  f"its variants are {list(self.task.variants)}")
            self.variant = variant
        self.rng = np.random.default_rng(seed)
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[self.arm_qpos] = Q_HOME + self.rng.normal(0.0, 1.0, 7) * self.cfg.home_noise
        d.qpos[self.finger_qpos] = self.cfg.controller.gripper_open
        self.task.sample_scene(self, self.rng, self.variant)
        angle = self.rng.uniform(0, 2 * np.pi)  # drawn for every mode so perturb does not shift other draws
        self.perturb_dir = np.array([np.cos(angle), np.sin(angle)]) if self._perturb_body else np.zeros(2)
        mujoco.mj_forward(m, d)
        # where sample_scene put each object, before anything settles: the draws of the task's declared
        # distribution (Task.placements), which the registry test checks
        self.placed_poses = {name: self.object_pose(name) for name in self.task.objects}
        p, R = self.controller.eef_pose(d)
        self.controller.set_target(d, p, R)
        self.controller.place_reference(d)
        self.controller.set_gripper(d, -1.0)
        self.last_target = make_pose(p, R)
        self.last_gripper = -1.0
        # let the objects settle on the table before the episode starts
        mujoco.mj_step(m, d, nstep=SETTLE_STEPS)
        mujoco.mj_forward(m, d)
        self._check_stable()
        self.num_steps = 0
        self._last_quats.clear()
        return self.observation()

    def step(self, action: np.ndarray) -> tuple[dict[str, np.ndarray], float, bool, dict]:
        """One control step with a delta action [7] (see mgtorch/envs/controller.py for the convention)."""
        success = self.act(action)
        return self.observation(), float(success), success, {"success": success}

    def step_target(self, p_target: np.ndarray, R_target: np.ndarray, gripper: float
                    ) -> tuple[dict[str, np.ndarray], float, bool, dict]:
        """One control step towards an absolute target pose (p* [3], R* [3, 3]) with gripper in [-1, 1]."""
        success = self.act_target(p_target, R_target, gripper)
        return self.observation(), float(success), success, {"success": success}

    def act(self, action: np.ndarray) -> bool:
        """`step` without building the observation; returns the task's success. Generation records the
        observation at the start of each step, so the one `step` builds after it would be built twice."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (7,):
            raise ConfigError(f"action must have shape (7,), got {action.shape}")
        p, R = self.controller.delta_to_target(self.data, action)
        return self.act_target(p, R, float(action[6]))

    def act_target(self, p_target: np.ndarray, R_target: np.ndarray, gripper: float) -> bool:
        """`step_target` without building the observation; returns the task's success."""
        m, d = self.model, self.data
        self.controller.set_target(d, p_target, R_target)
        self.controller.set_gripper(d, gripper)
        self.last_target = make_pose(p_target, R_target)
        self.last_gripper = gripper
        if self._perturb_body:
            self._perturb()
        monitor = self.monitor
        for n in self.controller.advance(d, self.n_substeps, m.opt.timestep):
            if monitor is None:
                mujoco.mj_step(m, d, nstep=n)
            else:
                monitor.run_steps(n)  # the same steps as mj_step's nstep loop, one call each
        self._refresh()
        self._check_stable()
        self.num_steps += 1
        return self.task.is_success(self)

    def _refresh(self) -> None:
        """Positions, frames and contacts of the state mj_step reached (it leaves them at the state its last step
        started from), so observations, success, the next measured pose and a render see the state that
        set_state(get_state()) reproduces. Not mj_forward: its mass matrix, actuator forces and constraint solve
        (three quarters of its cost) are for nothing read before the next mj_step, which computes them again
        from the integration state, so the physics is the same either way; forces and accelerations in `data`
        stay those of the last physics step."""
        m, d = self.model, self.data
        mujoco.mj_kinematics(m, d)
        mujoco.mj_comPos(m, d)  # the Jacobians of the next null-space update
        mujoco.mj_camlight(m, d)
        mujoco.mj_tendon(m, d)
        mujoco.mj_collision(m, d)

    def _perturb(self) -> None:
        """Carry the perturbed object one step along its path (kinematically, as if on a moving support)."""
        start, end = self.cfg.perturb_window
        if not start <= self.num_steps < end or self.is_grasping(self._perturb_body):
            return
        jid = self.model.body(self._perturb_body).jntadr[0]
        adr = self.model.jnt_qposadr[jid]
        step = self.perturb_dir * self.cfg.perturb_speed
        self.data.qpos[adr:adr + 2] += step

    def _check_stable(self) -> None:
        d = self.data
        # `not max <= 1e3` also catches a NaN or infinite velocity (max propagates NaN); .all and .max's own
        # reductions, without their Python wrappers
        if not np.logical_and.reduce(np.isfinite(d.qpos)) or not np.maximum.reduce(np.abs(d.qvel)) <= 1e3:
            raise SimulationError(f"simulation diverged at step {self.num_steps} (non-finite or huge velocity)")
        warnings = self._warnings
        if warnings[_BADQACC] > 0:
            raise SimulationError(f"MuJoCo reported bad accelerations at step {self.num_steps}")
        # on a bad position or velocity MuJoCo resets the state to the model's start and carries on: an attempt
        # would continue from there unflagged
        if warnings[_BADQPOS] > 0 or warnings[_BADQVEL] > 0:
            raise SimulationError(f"MuJoCo reset the simulation after a bad position or velocity at step "
                                  f"{self.num_steps}")

    # --- state -------------------------------------------------------------------------------------------------
    def get_state(self) -> np.ndarray:
        """Full integration state [S] (float64)."""
        s = np.empty(self.state_size)
        mujoco.mj_getState(self.model, self.data, s, STATE_SPEC)
        return s

    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from `get_state` (also recomputes derived quantities)."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_size,):
            raise ConfigError(f"state must have shape ({self.state_size},) for task {self.task.name!r}, "
                              f"got {state.shape}: was it recorded with another task or model?")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self._last_quats.clear()
        p, R = self.controller.eef_pose(self.data)
        mid = self.controller.mocap_id
        R_t = quat_to_matrix(quat_wxyz_to_xyzw(self.data.mocap_quat[mid]))
        self.last_target = make_pose(self.data.mocap_pos[mid], R_t)

    def reset_to(self, initial_state: np.ndarray, perturb_dir: np.ndarray | None = None) -> None:
        """Start an episode from a recorded initial state (a stored demo's `initial_state`), so that replaying its
        actions reproduces it: the step counter restarts and, in a dynamic scene, the object is carried along the
        demo's recorded direction (its `perturb_dir` attribute)."""
        self.set_state(initial_state)
        self.num_steps = 0
        if perturb_dir is not None:
            d = np.asarray(perturb_dir, dtype=np.float64)
            if d.shape != (2,):
                raise ConfigError(f"perturb_dir must be a horizontal direction of shape (2,), got {d.shape}")
            self.perturb_dir = d.copy() if self._perturb_body else np.zeros(2)

    # --- queries -------------------------------------------------------------------------------------------------
    def observed_quat(self, key: str, q_wxyz: np.ndarray, ref_wxyz: np.ndarray) -> np.ndarray:
        """The sign of quaternion observation ``key``: ``ref``'s side at an episode's first observation (after
        `reset` / `set_state`), then the side of the previous observation of ``key``.

        ``q`` and ``-q`` are the same rotation, but a policy sees a jump. A fixed rule (``w >= 0``) flips
        wherever ``w`` crosses 0, and a gripper pointing down (a half turn about a horizontal axis) sits right
        at ``w = 0``; any fixed reference still flips an object turned through a half turn from it. Following
        the previous sign keeps every episode's observations continuous; observing the same state twice gives
        the same value.
        """
        # a copy: q_wxyz may be a view of MuJoCo's data (xquat), which the next step overwrites in place
        q = quat_hemisphere(np.array(q_wxyz, dtype=np.float64), self._last_quats.get(key, ref_wxyz))
        self._last_quats[key] = q
        return q

    def eef_pose(self) -> np.ndarray:
        """Measured end-effector (grip site) pose T_world_eef [4, 4]."""
        return make_pose(self.data.site_xpos[self.site_id], self.data.site_xmat[self.site_id].reshape(3, 3))

    def object_pose(self, name: str) -> np.ndarray:
        """T_world_obj [4, 4] of a task object."""
        b = self.body_ids[name]
        return make_pose(self.data.xpos[b], self.data.xmat[b].reshape(3, 3))

    def gripper_width(self) -> float:
        return float(self.data.qpos[self.finger_qpos].sum())

    def body_geoms(self, name: str) -> frozenset[int]:
        """Ids of a task object's geoms."""
        return self._body_geoms[name]

    def contacts_between(self, geoms_a: set[int] | tuple[int, ...], geoms_b: set[int] | tuple[int, ...]) -> bool:
        """Whether any active contact touches one geom of each group."""
        d = self.data
        if d.ncon == 0:
            return False
        # a few contacts and geoms: set lookups beat np.isin's set-up 10x
        a = geoms_a if isinstance(geoms_a, (set, frozenset)) else set(geoms_a)
        b = geoms_b if isinstance(geoms_b, (set, frozenset)) else set(geoms_b)
        return any((g1 in a and g2 in b) or (g2 in a and g1 in b) for g1, g2 in d.contact.geom.tolist())

    def is_grasping(self, body: str) -> bool:
        """Both finger pads touch the body's geoms (robosuite's `check_grasp`)."""
        d = self.data
        if d.ncon == 0:
            return False
        geoms, (left, right) = self._body_geoms[body], self.pad_geoms
        pairs = d.contact.geom.tolist()
        return (any((g1 == left and g2 in geoms) or (g2 == left and g1 in geoms) for g1, g2 in pairs)
                and any((g1 == right and g2 in geoms) or (g2 == right and g1 in geoms) for g1, g2 in pairs))

    def is_success(self) -> bool:
        return self.task.is_success(self)

    def observation(self) -> dict[str, np.ndarray]:
        """robomimic observation dict: the low-dim keys, and `<camera>_image` (H, W, 3) uint8 per configured
        camera."""
        d, site = self.data, self.site_id
        q = d.qpos[self.arm_qpos]
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, d.site_xmat[site])
        obs = {
            "robot0_eef_pos": d.site_xpos[site].copy(),
            "robot0_eef_quat": quat_wxyz_to_xyzw(self.observed_quat("robot0_eef", quat, self.eef_quat_ref)),
            "robot0_gripper_qpos": d.qpos[self.finger_qpos] * _FINGER_SIGN,
            "robot0_joint_pos": q,
            "robot0_joint_pos_cos": np.cos(q),
            "robot0_joint_pos_sin": np.sin(q),
            "robot0_joint_vel": d.qvel[self.arm_dofs],
            "object": self.task.object_obs(self),
        }
        if self.renderer is not None:
            obs.update(self.renderer.render(d))
        return obs

    def datagen_info(self) -> dict[str, object]:
        """What generation needs at this step: eef pose, controller target, object poses, subtask signals."""
        return {
            "eef_pose": self.eef_pose(),
            "target_pose": self.last_target.copy(),
            "object_poses": {name: self.object_pose(name) for name in self.task.objects},
            "subtask_term_signals": {k: float(v) for k, v in self.task.subtask_signals(self).items()},
            "gripper_action": np.array([self.last_gripper]),
        }

    def env_args(self) -> dict:
        """robomimic's `env_args` record: enough to rebuild this environment (`EnvConfig(**env_kwargs)`). The
        camera fields appear only when cameras are configured, so a low-dim file's record is what it was
        before cameras existed."""
        from dataclasses import asdict

        kwargs = asdict(self.cfg) | {"variant": self.variant}
        if not self.cfg.cameras:
            del kwargs["cameras"], kwargs["camera_size"]
        return {"env_name": self.task.name, "type": "mgtorch", "env_kwargs": kwargs}

    def close(self) -> None:
        """Release the camera renderer's GL context (the env renders no more images)."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None

