"""The two-arm manipulation environment: two torque-driven Pandas (mgtorch/envs/bimanual/scene.py), each with its
own operational-space controller and gripper (mgtorch/envs/controller.py), 20 Hz control over 500 Hz physics.

    env = BimanualEnv(task="two_arm_lift_tray", variant="D0")
    obs = env.reset(seed=0)
    obs, reward, done, info = env.step(action)      # action [14]: robot0's 7-D delta action, then robot1's

Everything the single-arm `ManipulationEnv` does that does not depend on the number of arms is its code, inherited:
the integration state (`get_state`), stability checks, object queries, quaternion sign continuity, cameras. Per arm:
observations `robot0_*` / `robot1_*` (robosuite's names), `datagen_info` with both arms' poses stacked on an arm
axis ([2, 4, 4] eef and target poses, [2] gripper commands), and `is_grasping(body, arm)`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import mujoco
import numpy as np

from mgtorch.envs.base import (
    _FINGER_SIGN,
    ARM_JOINTS,
    FINGER_JOINTS,
    Q_HOME,
    SETTLE_STEPS,
    STATE_SPEC,
    EnvConfig,
    ManipulationEnv,
)
from mgtorch.envs.bimanual.registry import get_bimanual_task
from mgtorch.envs.bimanual.scene import ARM_PREFIXES, two_arm_model
from mgtorch.envs.bimanual.task import BimanualTask
from mgtorch.envs.controller import OSCController
from mgtorch.errors import ConfigError, UnknownNameError
from mgtorch.geometry_np import make_pose, quat_to_matrix, quat_wxyz_to_xyzw
from mgtorch.mujoco_log import ensure_mujoco_warnings_routed
from mgtorch.render.cameras import CameraRenderer, check_cameras, image_size

ACTION_DIM = 14


@dataclass
class Arm:
    """One arm's controller and indices into the model."""

    prefix: str
    controller: OSCController
    qpos: np.ndarray  # [7] arm joint qpos indices
    dofs: np.ndarray  # [7] arm joint dof indices
    finger_qpos: np.ndarray  # [2]
    pads: tuple[int, int]  # left and right pad geom ids
    eef_quat_ref: np.ndarray  # [4] wxyz, the eef orientation at the home posture (quaternion sign reference)

    @property
    def site_id(self) -> int:
        return self.controller.site_id


class BimanualEnv(ManipulationEnv):
    """A two-arm task's scene with both Pandas, their controllers and generation's bookkeeping."""

    action_dim = ACTION_DIM

    def __init__(self, cfg: EnvConfig | None = None, **overrides: object) -> None:  # noqa: PLR0915
        ensure_mujoco_warnings_routed()
        if cfg is None:
            try:
                cfg = EnvConfig(**overrides)  # type: ignore[arg-type]
            except TypeError as e:
                raise ConfigError(f"unknown environment option: {e}; valid options are "
                                  f"{list(EnvConfig.__dataclass_fields__)}") from None
        if cfg.perturb != "none":
            raise ConfigError(f"perturb={cfg.perturb!r}: two-arm tasks have no moving-object variant; use none")
        self.cfg = cfg
        self.task: BimanualTask = get_bimanual_task(cfg.task, cfg.variant)
        self.variant = cfg.variant
        self.model = m = two_arm_model(self.task.xml_file)
        self.data = mujoco.MjData(m)
        physics_hz = round(1.0 / m.opt.timestep)
        if physics_hz % cfg.control_hz:
            raise ConfigError(f"control_hz={cfg.control_hz} must divide the physics rate {physics_hz} Hz")
        self.n_substeps = physics_hz // cfg.control_hz
        home = mujoco.MjData(m)
        self.arms: list[Arm] = []
        for prefix in ARM_PREFIXES:
            ctrl = OSCController(m, cfg.controller, [prefix + j for j in ARM_JOINTS], Q_HOME, prefix=prefix)
            home.qpos[ctrl.qpos_ids] = Q_HOME
            fingers = m.jnt_qposadr[[m.joint(prefix + j).id for j in FINGER_JOINTS]]
            self.arms.append(Arm(prefix, ctrl, ctrl.qpos_ids, ctrl.dof_ids, fingers,
                                 (m.geom(prefix + "left_pad").id, m.geom(prefix + "right_pad").id), np.zeros(4)))
        mujoco.mj_kinematics(m, home)
        for arm in self.arms:
            mujoco.mju_mat2Quat(arm.eef_quat_ref, home.site_xmat[arm.site_id])
        # the single-arm attributes inherited code reads (arm 0's; e.g. a task's object_obs relative to the eef)
        self.controller = self.arms[0].controller
        self.site_id = self.controller.site_id
        self.arm_qpos = np.concatenate([a.qpos for a in self.arms])
        self.arm_dofs = np.concatenate([a.dofs for a in self.arms])
        self.body_ids = {name: m.body(name).id for name in self.task.objects}
        self._body_geoms = {name: frozenset(np.flatnonzero(m.geom_bodyid == b).tolist())
                            for name, b in self.body_ids.items()}
        self.state_size = mujoco.mj_stateSize(m, STATE_SPEC)
        self.rng = np.random.default_rng(0)
        self.num_steps = 0
        self.last_targets = np.tile(np.eye(4), (2, 1, 1))  # [2, 4, 4] each arm's last commanded target
        self.last_grippers = np.full(2, -1.0)
        self.perturb_dir = np.zeros(2)
        self._perturb_body = ""
        self._last_quats: dict[str, np.ndarray] = {}
        self.placed_poses: dict[str, np.ndarray] = {}
        self._warnings = self.data.warning.number
        self.monitor = None
        check_cameras(m, cfg.cameras, self.task.name)
        self.renderer = CameraRenderer(m, cfg.cameras, *image_size(cfg.camera_size), scene=self.task.name) \
            if cfg.cameras else None

    @property
    def last_target(self) -> np.ndarray:
        """[2, 4, 4]: each arm's last commanded target (the single-arm env's [4, 4], per arm)."""
        return self.last_targets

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
        for arm in self.arms:
            d.qpos[arm.qpos] = Q_HOME + self.rng.normal(0.0, 1.0, 7) * self.cfg.home_noise
            d.qpos[arm.finger_qpos] = self.cfg.controller.gripper_open
        self.task.sample_scene(self, self.rng, self.variant)
        mujoco.mj_forward(m, d)
        self.placed_poses = {name: self.object_pose(name) for name in self.task.objects}
        for a, arm in enumerate(self.arms):
            p, R = arm.controller.eef_pose(d)
            arm.controller.set_target(d, p, R)
            arm.controller.place_reference(d)
            arm.controller.set_gripper(d, -1.0)
            self.last_targets[a] = make_pose(p, R)
        self.last_grippers[:] = -1.0
        mujoco.mj_step(m, d, nstep=SETTLE_STEPS)
        mujoco.mj_forward(m, d)
        self._check_stable()
        self.num_steps = 0
        self._last_quats.clear()
        return self.observation()

    def act(self, action: np.ndarray) -> bool:
        """One control step with both arms' delta actions [14] (each arm's as the single-arm env's [7])."""
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (ACTION_DIM,):
            raise ConfigError(f"action must have shape ({ACTION_DIM},) (robot0's 7-D action, then robot1's), "
                              f"got {action.shape}")
        targets = np.empty((2, 4, 4))
        for a, arm in enumerate(self.arms):
            targets[a] = make_pose(*arm.controller.delta_to_target(self.data, action[7 * a:7 * a + 7]))
        return self.act_targets(targets, action[[6, 13]])

    def act_target(self, p_target: np.ndarray, R_target: np.ndarray, gripper: float) -> bool:
        raise ConfigError("a two-arm env takes both arms' targets: use act_targets(T_targets [2, 4, 4], grippers [2])")

    def act_targets(self, T_targets: np.ndarray, grippers: np.ndarray) -> bool:
        """One control step towards both arms' absolute targets T_world_target [2, 4, 4] with grippers [2] in
        [-1, 1]; returns the task's success."""
        m, d = self.model, self.data
        for a, arm in enumerate(self.arms):
            arm.controller.set_target(d, T_targets[a, :3, 3], T_targets[a, :3, :3])
            arm.controller.set_gripper(d, float(grippers[a]))
            self.last_targets[a] = T_targets[a]
            self.last_grippers[a] = float(grippers[a])
        # each controller moves its own reference in chunks (all at once unless its rate limit binds); the physics
        # runs to the next point where either moves it, so each arm's reference is placed exactly where and when
        # it would be alone
        plans = [arm.controller.advance(d, self.n_substeps, m.opt.timestep) for arm in self.arms]
        left = [next(p) for p in plans]
        done = 0
        while done < self.n_substeps:
            n = min(left)
            if self.monitor is None:
                mujoco.mj_step(m, d, nstep=n)
            else:
                self.monitor.run_steps(n)
            done += n
            for a in range(2):
                left[a] -= n
                if left[a] == 0 and done < self.n_substeps:
                    left[a] = next(plans[a])
        self._refresh()
        self._check_stable()
        self.num_steps += 1
        return self.task.is_success(self)

    # --- state -------------------------------------------------------------------------------------------------
    def set_state(self, state: np.ndarray) -> None:
        """Restore a state from `get_state` (also recomputes derived quantities and the arms' last targets)."""
        state = np.asarray(state, dtype=np.float64)
        if state.shape != (self.state_size,):
            raise ConfigError(f"state must have shape ({self.state_size},) for task {self.task.name!r}, "
                              f"got {state.shape}: was it recorded with another task or model?")
        mujoco.mj_setState(self.model, self.data, state, STATE_SPEC)
        mujoco.mj_forward(self.model, self.data)
        self._last_quats.clear()
        for a, arm in enumerate(self.arms):
            mid = arm.controller.mocap_id
            R_t = quat_to_matrix(quat_wxyz_to_xyzw(self.data.mocap_quat[mid]))
            self.last_targets[a] = make_pose(self.data.mocap_pos[mid], R_t)

    # --- queries -----------------------------------------------------------------------------------------------
    def eef_pose(self, arm: int = 0) -> np.ndarray:
        """Measured pose T_world_eef [4, 4] of arm `arm`'s grip site."""
        s = self.arms[arm].site_id
        return make_pose(self.data.site_xpos[s], self.data.site_xmat[s].reshape(3, 3))

    def eef_poses(self) -> np.ndarray:
        """[2, 4, 4]: both arms' measured T_world_eef."""
        return np.stack([self.eef_pose(a) for a in range(2)])

    def gripper_width(self, arm: int = 0) -> float:
        return float(self.data.qpos[self.arms[arm].finger_qpos].sum())

    def is_grasping(self, body: str, arm: int | None = None) -> bool:
        """Both pads of arm `arm` (None: of either arm) touch the body's geoms (robosuite's `check_grasp`)."""
        d = self.data
        if d.ncon == 0:
            return False
        geoms, pairs = self._body_geoms[body], d.contact.geom.tolist()
        for a in (range(2) if arm is None else (arm,)):
            left, right = self.arms[a].pads
            if (any((g1 == left and g2 in geoms) or (g2 == left and g1 in geoms) for g1, g2 in pairs)
                    and any((g1 == right and g2 in geoms) or (g2 == right and g1 in geoms) for g1, g2 in pairs)):
                return True
        return False

    def observation(self) -> dict[str, np.ndarray]:
        """robomimic / robosuite two-arm observation dict: `robot0_*` and `robot1_*` low-dim keys, `object`, and
        `<camera>_image` per configured camera."""
        d = self.data
        obs: dict[str, np.ndarray] = {}
        for arm in self.arms:
            q = d.qpos[arm.qpos]
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, d.site_xmat[arm.site_id])
            r = arm.prefix
            obs |= {
                r + "eef_pos": d.site_xpos[arm.site_id].copy(),
                r + "eef_quat": quat_wxyz_to_xyzw(self.observed_quat(r + "eef", quat, arm.eef_quat_ref)),
                r + "gripper_qpos": d.qpos[arm.finger_qpos] * _FINGER_SIGN,
                r + "joint_pos": q,
                r + "joint_pos_cos": np.cos(q),
                r + "joint_pos_sin": np.sin(q),
                r + "joint_vel": d.qvel[arm.dofs],
            }
        obs["object"] = self.task.object_obs(self)
        if self.renderer is not None:
            obs.update(self.renderer.render(d))
        return obs

    def datagen_info(self) -> dict[str, object]:
        """Both arms' eef and target poses [2, 4, 4] and gripper commands [2], object poses, subtask signals."""
        return {
            "eef_pose": self.eef_poses(),
            "target_pose": self.last_targets.copy(),
            "object_poses": {name: self.object_pose(name) for name in self.task.objects},
            "subtask_term_signals": {k: float(v) for k, v in self.task.subtask_signals(self).items()},
            "gripper_action": self.last_grippers.copy(),
        }

    def env_args(self) -> dict:
        """robomimic's `env_args` record (type `mgtorch_bimanual`: `BimanualEnv(**env_kwargs)` rebuilds it)."""
        kwargs = asdict(self.cfg) | {"variant": self.variant}
        if not self.cfg.cameras:
            del kwargs["cameras"], kwargs["camera_size"]
        return {"env_name": self.task.name, "type": "mgtorch_bimanual", "env_kwargs": kwargs}
