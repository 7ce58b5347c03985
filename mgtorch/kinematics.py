"""Panda forward kinematics, Jacobians and inverse kinematics in torch, built from the shipped MJCF.

The chain is pytorch-kinematics' ``SerialChain`` from body ``link0`` to the site ``grip_site`` (on body
``hand``), parsed from the same compiled scene the simulator loads (``envs/tasks/stack.xml`` by default), so
it cannot drift from the physics model. Frames and conventions:

- Every pose is ``[..., 4, 4]`` in the **world** frame, exactly MuJoCo's ``site_xpos`` / ``site_xmat`` and
  ``xpos`` / ``xmat``: pytorch-kinematics works in the frame of the chain's root (``link0``), and
  ``PandaKinematics`` left-multiplies by ``T_world_base``, the fixed pose of ``link0`` read from the model.
- ``q`` is ``[..., 7]``: MuJoCo ``qpos`` of ``joint1 .. joint7`` (radians). The fingers are not part of the
  chain; they do not move ``grip_site``.
- Jacobians are ``[..., 6, 7]`` geometric Jacobians of ``grip_site`` in the world frame, rows (linear;
  angular), i.e. ``np.vstack((jacp, jacr))`` of MuJoCo's ``mj_jacSite``.

Two fixes to pytorch-kinematics 0.10.0 live here and only here:

- its MJCF parser looks joint types up with MuJoCo's ``np.int32`` values in a dict keyed by ``mjtJoint``
  enums, which raises ``KeyError: np.int32(3)`` on current MuJoCo; ``patch_pk_joint_type_map`` swaps that dict
  for one keyed by plain ints.
- the parser stores link offsets in float32 (errors up to ~1e-6 in the grip site's rotation matrix); the
  offsets and joint axes of the serial path are rewritten in float64 from the compiled ``MjModel`` before the
  chain is flattened, and the joint limits are read from it.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import NamedTuple

import mujoco
import numpy as np
import pytorch_kinematics as pk
import pytorch_kinematics.mjcf as pk_mjcf
import pytorch_kinematics.transforms as pk_tf
import torch
from torch import Tensor, nn

from mgtorch import geometry as g
from mgtorch.errors import MGTorchError, UnknownNameError

__all__ = [
    "ARM_JOINTS",
    "BASE_BODY",
    "EEF_SITE",
    "PANDA_SCENE_XML",
    "IKResult",
    "KinematicsError",
    "PandaKinematics",
    "build_panda_chain",
    "patch_pk_joint_type_map",
]

PANDA_SCENE_XML = Path(__file__).parent / "envs" / "tasks" / "stack.xml"
ARM_JOINTS = tuple(f"joint{i}" for i in range(1, 8))
BASE_BODY = "link0"
EEF_SITE = "grip_site"


class KinematicsError(MGTorchError, ValueError):
    """The robot model or the inputs do not fit the kinematic chain."""


class IKResult(NamedTuple):
    """What ``PandaKinematics.ik`` returns (unpacks as ``q, pos_err, rot_err``).

    q: ``[..., 7]`` joint positions within the joint limits.
    pos_err: ``[...]`` distance (m) between the reached and the target grip-site position.
    rot_err: ``[...]`` geodesic angle (rad) between the reached and the target orientation.
    """

    q: Tensor
    pos_err: Tensor
    rot_err: Tensor


class _IntKeyedMap(dict):
    """A dict keyed by plain ints that also answers numpy integers and int enums (``np.int32(3)``)."""

    def __missing__(self, key: object) -> str:
        if type(key) is not int and int(key) in self:  # type: ignore[call-overload]
            return self[int(key)]  # type: ignore[call-overload]
        raise KinematicsError(f"pytorch-kinematics cannot model joint type {key!r} (only hinge, slide).")


def patch_pk_joint_type_map() -> None:
    """Make pytorch-kinematics' MJCF parser accept the ``np.int32`` joint types current MuJoCo returns.

    Idempotent; replaces ``pytorch_kinematics.mjcf.JOINT_TYPE_MAP`` (read at parse time) in place of editing
    the installed package.
    """
    if not isinstance(pk_mjcf.JOINT_TYPE_MAP, _IntKeyedMap):
        pk_mjcf.JOINT_TYPE_MAP = _IntKeyedMap({int(k): v for k, v in pk_mjcf.JOINT_TYPE_MAP.items()})


def _pose64(pos: np.ndarray, quat_wxyz: np.ndarray) -> Tensor:
    """``[4, 4]`` float64 pose from a MuJoCo position and (w, x, y, z) quaternion."""
    quat = g.quat_wxyz_to_xyzw(torch.as_tensor(quat_wxyz, dtype=torch.float64))
    return g.make_pose(torch.as_tensor(pos, dtype=torch.float64), g.quat_to_matrix(quat))


def _load_model(xml_file: Path) -> mujoco.MjModel:
    if not xml_file.is_file():
        raise KinematicsError(f"MJCF scene {xml_file} is missing; pass the path of a scene with the Panda.")
    return mujoco.MjModel.from_xml_path(str(xml_file))


def _base_pose(model: mujoco.MjModel) -> Tensor:
    """``[4, 4]`` float64 ``T_world_base`` of ``link0``, which must not move with any joint."""
    body = model.body(BASE_BODY).id
    b = body
    while b != 0:
        if model.body_jntnum[b] or model.body_mocapid[b] >= 0:
            raise KinematicsError(f"body {BASE_BODY!r} must be fixed in the world; it moves with body {b}.")
        b = model.body_parentid[b]
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    pos, rot = torch.as_tensor(data.xpos[body].copy()), torch.as_tensor(data.xmat[body].reshape(3, 3).copy())
    return g.make_pose(pos, rot)


def build_panda_chain(xml_file: Path | str = PANDA_SCENE_XML) -> tuple[pk.SerialChain, Tensor, Tensor]:
    """The float64 CPU chain ``link0 -> grip_site`` and what pytorch-kinematics does not store.

    Args:
        xml_file: an MJCF scene that contains the Panda of ``envs/assets/panda.xml`` (``<include>``s allowed).
    Returns:
        ``(chain, T_world_base [4, 4], limits [2, 7])``; ``limits`` rows: (lower; upper) from ``jnt_range``.
    Raises:
        KinematicsError: the file is missing or its arm is not the 7-hinge chain this module assumes.
    """
    xml_file = Path(xml_file)
    model = _load_model(xml_file)
    patch_pk_joint_type_map()
    # MjSpec.to_xml inlines the <include>s, so the parser sees the scene exactly as compiled here; parsing
    # from link0 leaves out the objects' free joints, which pytorch-kinematics cannot model.
    xml = mujoco.MjSpec.from_file(str(xml_file)).to_xml()
    full = pk.build_chain_from_mjcf(xml, body=BASE_BODY).to(dtype=torch.float64)
    chain = pk.SerialChain(full, EEF_SITE, BASE_BODY, dtype=torch.float64)
    if tuple(chain.get_joint_parameter_names()) != ARM_JOINTS:
        raise KinematicsError(f"expected joints {ARM_JOINTS} from {BASE_BODY} to {EEF_SITE} in {xml_file}.")

    limits = torch.zeros(2, len(ARM_JOINTS), dtype=torch.float64)
    for name in chain.get_frame_names(exclude_fixed=False)[1:]:  # the root's offset is T_world_base
        frame = chain.find_frame(name)
        if frame.name == EEF_SITE:
            site = model.site(EEF_SITE)
            frame.link.offset = pk_tf.Transform3d(matrix=_pose64(site.pos, site.quat))
            continue
        body = model.body(frame.name)
        frame.link.offset = pk_tf.Transform3d(matrix=_pose64(body.pos, body.quat))
        if frame.joint.joint_type == "fixed":
            continue
        joint = model.joint(frame.joint.name)
        # pytorch-kinematics rotates about the body origin and from angle 0: MuJoCo agrees only when the
        # joint sits at the origin (pos = 0) and its reference (qpos0) is 0, which the shipped Panda has.
        if joint.type[0] != mujoco.mjtJoint.mjJNT_HINGE or np.any(joint.pos) or model.qpos0[joint.qposadr[0]]:
            raise KinematicsError(f"joint {joint.name!r} must be a hinge at its body origin with ref 0.")
        frame.joint.offset = None
        frame.joint.axis = torch.as_tensor(joint.axis / np.linalg.norm(joint.axis), dtype=torch.float64)
        limits[:, ARM_JOINTS.index(joint.name)] = torch.as_tensor(joint.range, dtype=torch.float64)
    # Flatten again now that the frames hold the float64 values.
    chain = pk.SerialChain(chain, EEF_SITE, BASE_BODY, dtype=torch.float64)
    return chain, _base_pose(model), limits


def _dls_step(J: Tensor, e: Tensor, reg: Tensor) -> Tensor:
    """Damped least squares ``J^T (J J^T + reg)^-1 e``: ``J [B, 6, n]``, ``e [B, 6]``, ``reg [B, 6, 6]``.

    Returns ``[B, n]``; a zero column of ``J`` gives a zero step for that joint.
    """
    Jt = J.transpose(-1, -2)
    return (Jt @ torch.linalg.solve(J @ Jt + reg, e[..., None]))[..., 0]


class PandaKinematics(nn.Module):
    """Differentiable FK, Jacobian and damped-least-squares IK of the Panda grip site, in the world frame.

    Inputs broadcast over leading dimensions (``[..., 7]`` joints, ``[..., 4, 4]`` poses) and must have the
    module's dtype and device; ``.to(dtype, device)`` moves it (always re-derived from the float64 master, so
    a float32 round trip loses nothing).

    Args:
        dtype, device: of the buffers and of every output.
        xml_file: scene MJCF holding the Panda (default: ``envs/tasks/stack.xml``).
        analytical_grad: use pytorch-kinematics' Jacobian-based backward for FK (fast; first order only).
            ``False`` records the FK graph for plain autograd (needed for double backward).
    """

    def __init__(
        self,
        dtype: torch.dtype = torch.float64,
        device: torch.device | str = "cpu",
        xml_file: Path | str = PANDA_SCENE_XML,
        analytical_grad: bool = True,
    ) -> None:
        super().__init__()
        self._chain64, T_world_base, limits = build_panda_chain(xml_file)
        self._masters = {"T_world_base": T_world_base, "q_min": limits[0], "q_max": limits[1]}
        self.analytical_grad = analytical_grad
        self.frame_names: tuple[str, ...] = tuple(self._chain64.get_frame_names(exclude_fixed=False))
        for name, value in self._masters.items():
            self.register_buffer(name, value.clone(), persistent=False)
        self.to(dtype=dtype, device=device)

    T_world_base: Tensor  # [4, 4] pose of link0 in the world
    q_min: Tensor  # [7] lower joint limits (rad)
    q_max: Tensor  # [7] upper joint limits (rad)

    def _apply(self, fn, recurse=True):  # type: ignore[no-untyped-def]
        super()._apply(fn, recurse)
        ref = self.T_world_base
        for name, value in self._masters.items():
            setattr(self, name, value.to(dtype=ref.dtype, device=ref.device))
        self.chain = copy.deepcopy(self._chain64).to(dtype=ref.dtype, device=ref.device)
        return self

    # ------------------------------------------------------------------------------------------ helpers

    def _check(self, name: str, x: Tensor) -> None:
        ref = self.T_world_base
        if x.dtype != ref.dtype or x.device != ref.device:
            raise KinematicsError(
                f"{name} is {x.dtype} on {x.device} but the kinematics are {ref.dtype} on {ref.device}; "
                "call .to(...) on one of them."
            )

    def _flat(self, q: Tensor) -> tuple[Tensor, torch.Size]:
        """``q [..., 7] -> ([B, 7], leading shape)`` after checking shape, dtype and device."""
        if q.shape[-1] != len(ARM_JOINTS):
            raise KinematicsError(f"q must be [..., 7] (joint1..joint7); got shape {tuple(q.shape)}.")
        self._check("q", q)
        return q.reshape(-1, len(ARM_JOINTS)), q.shape[:-1]

    def _frames_in_base(self, q2: Tensor) -> Tensor:
        """``[F, B, 4, 4]`` pose of every chain frame in the ``link0`` frame, for ``q2 [B, 7]``."""
        return self.chain.forward_kinematics_tensor(q2, analytical_grad=self.analytical_grad)

    # ---------------------------------------------------------------------------------------- public API

    def forward(self, q: Tensor) -> Tensor:
        """``T_world_eef [..., 4, 4]`` of the grip site for ``q [..., 7]`` (MuJoCo's site_xpos, site_xmat)."""
        q2, batch = self._flat(q)
        T_base_eef = self._frames_in_base(q2)[self.chain.frame_to_idx[EEF_SITE]]
        return (self.T_world_base @ T_base_eef).reshape(*batch, 4, 4)

    def fk_frames(self, q: Tensor, names: tuple[str, ...] | list[str] | None = None) -> dict[str, Tensor]:
        """World poses ``[..., 4, 4]`` of the named chain frames (default: all of ``self.frame_names``).

        Frames are the bodies ``link0 .. link7``, ``hand`` (MuJoCo's ``xpos``/``xmat``) and ``grip_site``.
        """
        names = self.frame_names if names is None else tuple(names)
        unknown = [n for n in names if n not in self.frame_names]
        if unknown:
            raise UnknownNameError(f"unknown frames {unknown}; the chain has {list(self.frame_names)}.")
        q2, batch = self._flat(q)
        frames = self._frames_in_base(q2)
        idx = self.chain.frame_to_idx
        return {n: (self.T_world_base @ frames[idx[n]]).reshape(*batch, 4, 4) for n in names}

    def jacobian(self, q: Tensor) -> Tensor:
        """``[..., 6, 7]`` world-frame geometric Jacobian of the grip site, rows (linear; angular).

        Equal to ``np.vstack((jacp, jacr))`` of ``mj_jacSite`` restricted to the arm's dofs.
        """
        return self.jacobian_and_pose(q)[0]

    def jacobian_and_pose(self, q: Tensor) -> tuple[Tensor, Tensor]:
        """``(J [..., 6, 7], T_world_eef [..., 4, 4])`` from one FK pass."""
        q2, batch = self._flat(q)
        frames = self._frames_in_base(q2)
        J_base, T_base_eef = self.chain.jacobian_tensor(q2, ret_eef_pose=True, all_transforms=frames)
        R = self.T_world_base[:3, :3]
        J = torch.cat((R @ J_base[:, :3], R @ J_base[:, 3:]), dim=-2)
        return J.reshape(*batch, 6, len(ARM_JOINTS)), (self.T_world_base @ T_base_eef).reshape(*batch, 4, 4)

    def clamp(self, q: Tensor) -> Tensor:
        """``q [..., 7]`` clamped to the MJCF joint ranges."""
        return torch.maximum(torch.minimum(q, self.q_max), self.q_min)

    @torch.no_grad()
    def ik(
        self,
        T_target: Tensor,
        q0: Tensor,
        iters: int = 100,
        damping: float = 1e-3,
        max_step: float = 0.2,
        pos_tol: float | None = 1e-6,
        rot_tol: float | None = 1e-6,
    ) -> IKResult:
        """Damped-least-squares IK of the grip site, batched, joint limits enforced by clamping.

        Each iteration takes ``dq = J^T (J J^T + lam^2 I)^-1 e`` with ``e`` the world-frame error (position;
        rotation vector of ``R_target R^T``) and the Levenberg-Marquardt damping of Sugihara (2011),
        ``lam^2 = |e|^2 / 2 + damping^2``: heavy far from the target, where the linearisation is poor, and
        vanishing near it, so the last iterations converge like Gauss-Newton even close to a singularity
        (on random reachable targets it converged more often than a fixed damping of 1e-2 or 1e-3 for start
        perturbations of 0.1, 0.3 and 1 rad). Joints held
        at a limit that the step would push past are dropped and the step re-solved without them; the step is
        scaled so that no joint moves more than ``max_step`` rad, and ``q + dq`` is clamped to the limits.
        Stops early once every element is within ``pos_tol`` (m) and ``rot_tol`` (rad); pass ``None`` to
        always run ``iters`` iterations (this also avoids one host sync per iteration on a GPU). No gradient
        flows through the solve.

        Args:
            T_target: ``[..., 4, 4]`` target ``T_world_eef``.
            q0: ``[..., 7]`` initial joints (clamped first); broadcast against ``T_target``.
        Returns:
            ``IKResult(q [...,7], pos_err [...], rot_err [...])`` measured at the returned ``q``.
        """
        self._check("T_target", T_target)
        batch = np.broadcast_shapes(T_target.shape[:-2], q0.shape[:-1])
        T_target = T_target.expand(*batch, 4, 4).reshape(-1, 4, 4)
        q, _ = self._flat(q0.expand(*batch, len(ARM_JOINTS)))
        q = self.clamp(q)
        eye = torch.eye(6, dtype=q.dtype, device=q.device)
        check = pos_tol is not None and rot_tol is not None
        for i in range(iters + 1):
            J, T = self.jacobian_and_pose(q)
            e_pos = T_target[:, :3, 3] - T[:, :3, 3]
            e_rot = g.matrix_to_axis_angle(T_target[:, :3, :3] @ T[:, :3, :3].transpose(-1, -2))
            pos_err, rot_err = e_pos.norm(dim=-1), e_rot.norm(dim=-1)
            if i == iters or (check and bool(((pos_err <= pos_tol) & (rot_err <= rot_tol)).all())):
                break
            e = torch.cat((e_pos, e_rot), dim=-1)
            reg = (0.5 * (e * e).sum(-1) + damping**2)[:, None, None] * eye
            dq = _dls_step(J, e, reg)
            # A joint held at a limit that the step pushes further out would swallow its share of the step
            # and stall the solve there; solve again without it so the other six joints take over.
            blocked = ((q >= self.q_max) & (dq > 0)) | ((q <= self.q_min) & (dq < 0))
            dq = _dls_step(J * ~blocked[:, None, :], e, reg)
            scale = (max_step / dq.abs().amax(dim=-1, keepdim=True).clamp_min(1e-12)).clamp(max=1.0)
            q = self.clamp(q + scale * dq)
        return IKResult(q.reshape(*batch, 7), pos_err.reshape(batch), rot_err.reshape(batch))
