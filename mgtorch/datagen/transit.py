"""How the hand gets to a segment's first pose: `datagen.transit=linear|plan|optimize`.

linear    MimicGen's straight interpolation in pose space (`transit_poses`; the default).
plan      a collision-free joint-space path by OMPL (mgtorch/datagen/planning.py) to an IK solution of the first
          pose, checked by MuJoCo against the scene with the held object moving with the hand.
optimize  joint-space trajectory optimisation by autograd through the kinematics (mgtorch/datagen/trajopt.py),
          warm-started from linear (`datagen.optimize_init=linear`) or from plan's path and linear
          (`optimize_init=plan`), then checked by the same MuJoCo check.

plan and optimize return joint paths; they are executed as the grip-site poses of their states (FK), through the
same pose controller and delta actions as every other step, so the stored actions keep the datasets' one action
space (the controller's null space may hold the elbow elsewhere than the path did; the hand and the held object,
which are what pass the obstacles, follow the poses). A transit that cannot be found raises `TransitFailed`, which
ends the attempt (stats.json: `aborted`).

`skill_start` trims a segment to its part near the reference object (`datagen.skill_radius`, SkillMimicGen's
skill segment), so that the free-space motion before it becomes transit.
"""

from __future__ import annotations

import weakref

import numpy as np
import torch

from mgtorch.datagen.collision import ConfigChecker
from mgtorch.datagen.feasibility import kinematics, solve_targets
from mgtorch.datagen.planning import TransitFailed, densify, plan_path
from mgtorch.datagen.trajopt import TransitCost, optimize, warm_starts
from mgtorch.geometry import interpolate_poses

MAX_JOINT_STEP = 0.06  # rad per control step (1.2 rad/s, 55% of joints 1-4's speed limit)
MAX_EEF_STEP = 0.03  # m per control step (0.6 m/s)

_checkers: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()  # env -> its ConfigChecker (built once)


def transit_poses(T_from: np.ndarray, T_to: np.ndarray, num_interpolation_steps: int,
                  num_fixed_steps: int = 0) -> np.ndarray:
    """The poses executed before a segment's first pose T_to: [n + f, 4, 4] (T_world_target).

    n = num_interpolation_steps poses at k / (n + 1) of the way from T_from (excluded) to T_to (positions linear,
    rotations in equal steps about the fixed axis of R_to R_from^T, `interpolate_poses`), then f copies of T_to.
    T_to itself is not among the n: it is the segment's pose 0, which the segment executes (once) next.
    """
    with torch.inference_mode():  # a hundred small ops: skipping autograd's bookkeeping saves a sixth
        path = interpolate_poses(torch.from_numpy(T_from), torch.from_numpy(T_to), num_interpolation_steps + 2)
    interior = path.numpy()[1:-1]  # [n, 4, 4]
    return np.concatenate([interior, np.repeat(T_to[None], num_fixed_steps, axis=0)])


def skill_start(src_targets: np.ndarray, T_obj_src: np.ndarray | None, radius: float) -> int:
    """Index of the first of src_targets [T, 4, 4] within `radius` m (horizontally) of the source's reference
    object T_obj_src [4, 4]; 0 with radius 0, no object, or no target that near."""
    if radius <= 0 or T_obj_src is None:
        return 0
    near = np.linalg.norm(src_targets[:, :2, 3] - T_obj_src[:2, 3], axis=-1) <= radius
    return int(np.argmax(near)) if near.any() else 0


def checker(env) -> ConfigChecker:
    if env not in _checkers:
        _checkers[env] = ConfigChecker(env)
    return _checkers[env]


def _joint_path(env, cfg, T_start: np.ndarray, T_to: np.ndarray, held: str | None) -> np.ndarray:
    """Q [M, 7]: the arm's joints now (row 0) to an IK solution of T_to (last row), collision-checked."""
    kin = kinematics(str(env.task.xml_file))
    q_now = env.data.qpos[env.arm_qpos].copy()
    goal = solve_targets(kin, T_to[None], q_now)
    if not bool(goal.ok.all()):
        raise TransitFailed("transit_goal_ik")
    chk = checker(env)
    chk.setup(held)
    if cfg.transit == "plan":
        Q = plan_path(chk, q_now, goal.q[0].numpy(), kin.q_min.numpy(), kin.q_max.numpy(), cfg.plan_time)
        return densify(kin, Q, MAX_JOINT_STEP, MAX_EEF_STEP)
    if chk.penetrates(goal.q[0].numpy()):
        raise TransitFailed("plan_goal_in_collision")
    chk.allow(goal.q[0].numpy())
    plan = None
    if cfg.optimize_init == "plan":
        try:
            plan = plan_path(chk, q_now, goal.q[0].numpy(), kin.q_min.numpy(), kin.q_max.numpy(), cfg.plan_time)
        except TransitFailed:  # no plan in time: the linear initialisations alone
            plan = None
    for Q in optimize_paths(kin, chk, q_now, T_start, T_to, plan):  # cheapest first; the first MuJoCo passes
        if chk.path_valid(densify(kin, Q, MAX_JOINT_STEP / 3, MAX_EEF_STEP / 3)):
            return densify(kin, Q, MAX_JOINT_STEP, MAX_EEF_STEP)
    raise TransitFailed("optimize_collides")


def optimize_paths(kin, chk: ConfigChecker, q_now: np.ndarray, T_start: np.ndarray, T_to: np.ndarray,
                   plan: np.ndarray | None = None) -> list[np.ndarray]:
    """The optimised initialisations, lowest final cost first: each Q [N + 1, 7] from q_now. They are the linear
    transit and its variants (trajopt.INITS), after a planned path plan [M, 7] (q_now to the goal) when given."""
    length = float(np.linalg.norm(T_to[:3, 3] - T_start[:3, 3]))
    if plan is not None:  # the plan's own grip-site path, which goes around what the straight line goes through
        with torch.no_grad():
            pos = kin(torch.as_tensor(plan))[:, :3, 3].numpy()
        length = max(length, float(np.linalg.norm(np.diff(pos, axis=0), axis=-1).sum()))
    n = int(np.clip(np.ceil(length / 0.02), 10, 50))  # waypoints about 2 cm apart
    lin = interpolate_poses(torch.from_numpy(T_start), torch.from_numpy(T_to), n + 1).numpy()[1:]  # [n, 4, 4]
    inits = warm_starts(lin)  # [B, n, 4, 4]
    B = len(inits)
    reach = solve_targets(kin, inits.reshape(-1, 4, 4), q_now)
    Q0 = reach.q.reshape(B, n, 7)
    if plan is not None:
        Q0 = torch.cat((torch.as_tensor(resample(plan, n))[None], Q0))
    boxes = scene_boxes(chk)
    # ChainPoints differentiates the cost itself; plain-autograd FK for the reference (bench.transit) on this cost
    autograd_kin = kinematics(str(chk.env.task.xml_file), analytical_grad=False)
    cost = TransitCost(autograd_kin, torch.as_tensor(q_now), torch.as_tensor(T_to), boxes, held_points(chk))
    Q, c = optimize(cost, Q0)
    return [np.concatenate([q_now[None], Q[b].numpy()]) for b in torch.argsort(c).tolist()]


def resample(Q: np.ndarray, n: int) -> np.ndarray:
    """[n, 7]: the path Q [M, 7] (states joined linearly in joint space) at k / n of its length, k = 1 .. n (its
    start left out: the fixed q0; its end the last row)."""
    seg = np.linalg.norm(np.diff(Q, axis=0), axis=-1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    at = s[-1] * np.arange(1, n + 1) / n
    return np.stack([np.interp(at, s, Q[:, j]) for j in range(Q.shape[1])], axis=-1)


def scene_boxes(chk: ConfigChecker) -> tuple[torch.Tensor, torch.Tensor]:
    """(T_world_box [G, 4, 4], half [G, 3]): the oriented bounding box of every collidable geom that does not
    move with the hand, in the checker's scene (planes left out: the floor is below the table)."""
    m, d = chk.model, chk.data
    chk._place(chk.env.data.qpos[chk.arm_qpos])
    keep = [g for g in range(m.ngeom) if not chk.moving[g] and (m.geom_contype[g] or m.geom_conaffinity[g])
            and m.geom_type[g] != 0]  # 0: mjGEOM_PLANE
    T = np.tile(np.eye(4), (len(keep), 1, 1))
    for i, g in enumerate(keep):
        R = d.geom_xmat[g].reshape(3, 3)
        T[i, :3, :3] = R
        T[i, :3, 3] = d.geom_xpos[g] + R @ m.geom_aabb[g, :3]
    half = m.geom_aabb[keep, 3:] if keep else np.zeros((0, 3))
    return torch.as_tensor(T), torch.as_tensor(np.asarray(half))


def held_points(chk: ConfigChecker) -> torch.Tensor:
    """[H, 3] points on the held object's geoms (their box centres and corners) in the grip-site frame."""
    if chk.held is None:
        return torch.zeros(0, 3, dtype=torch.float64)
    m, d = chk.model, chk.data
    chk._place(chk.env.data.qpos[chk.arm_qpos])
    T_eef = np.eye(4)
    T_eef[:3, 3], T_eef[:3, :3] = d.site_xpos[chk.site], d.site_xmat[chk.site].reshape(3, 3)
    corners = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 1)], dtype=np.float64)
    pts = []
    for g in np.nonzero(m.geom_bodyid == chk.held)[0]:
        R = d.geom_xmat[g].reshape(3, 3)
        local = m.geom_aabb[g, :3] + corners * m.geom_aabb[g, 3:]
        pts.append(d.geom_xpos[g] + local @ R.T)
    world = np.concatenate(pts)
    return torch.as_tensor((world - T_eef[:3, 3]) @ T_eef[:3, :3])


def transit(env, cfg, T_start: np.ndarray, T_to: np.ndarray, held: str | None) -> np.ndarray:
    """The poses [n, 4, 4] to execute before the segment's first pose T_to, by cfg.transit (see the module
    docstring); T_start [4, 4] is where a linear transit starts. Raises TransitFailed."""
    if cfg.transit == "linear":
        return transit_poses(T_start, T_to, cfg.num_interpolation_steps, cfg.num_fixed_steps)
    Q = _joint_path(env, cfg, T_start, T_to, held)
    kin = kinematics(str(env.task.xml_file))
    with torch.no_grad():
        poses = kin(torch.as_tensor(Q[1:-1])).numpy()  # the last state is T_to: the segment's tick 0
    return np.concatenate([poses, np.repeat(T_to[None], cfg.num_fixed_steps, axis=0)])
