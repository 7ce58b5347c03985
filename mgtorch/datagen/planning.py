"""`datagen.transit=plan`: a collision-free joint-space path by OMPL's RRTConnect, shortcut-smoothed.

The path runs from the arm's joints now to an IK solution (mgtorch/datagen/feasibility.py) of the segment's first
pose; every state and every motion between states (at OMPL's resolution, 1% of the joint space's extent, about
0.1 rad) is checked by MuJoCo against the scene (`ConfigChecker`, mgtorch/datagen/collision.py), the held object
moving with the hand. OMPL's `simplifySolution` shortcuts and smooths the path; `densify` then cuts it into
control steps that move no joint more than `max_joint_step` rad and the grip site no more than `max_eef_step` m.

OMPL draws from its own random generator, which `plan_path` seeds once per process (OMPL_SEED): one process
plans the same attempts alike, but with workers > 1 which worker plans which attempt varies, and so do the paths
(linear and optimize do not depend on it).
"""

from __future__ import annotations

import numpy as np
import torch

from mgtorch.datagen.collision import ConfigChecker
from mgtorch.errors import ConfigError
from mgtorch.kinematics import PandaKinematics

try:
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou
except ImportError:  # the [plan] extra is not installed
    ob = og = ou = None


OMPL_SEED = 1
_seeded = False


class TransitFailed(Exception):
    """A transit could not be planned; `reason` is what stats.json counts it under."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


def require_ompl() -> None:
    if ob is None:
        raise ConfigError("datagen.transit=plan and datagen.optimize_init=plan need OMPL's Python bindings: "
                          "pip install -e '.[plan]' (ompl==2.0.1)")


def plan_path(checker: ConfigChecker, q_start: np.ndarray, q_goal: np.ndarray, q_min: np.ndarray,
              q_max: np.ndarray, time_limit: float = 2.0) -> np.ndarray:
    """Q [N, 7] from q_start to q_goal (both included), every state valid; raises TransitFailed."""
    require_ompl()
    global _seeded
    if not _seeded:  # OMPL takes a seed only before its first draw
        ou.setLogLevel(ou.LogLevel.LOG_WARN)
        ou.RNG.setSeed(OMPL_SEED)
        _seeded = True
    if checker.penetrates(q_goal):
        raise TransitFailed("plan_goal_in_collision")
    checker.allow(q_goal)  # closer than the clearance there: the segment itself runs there next
    space = ob.RealVectorStateSpace(7)
    bounds = ob.RealVectorBounds(7)
    for j in range(7):
        bounds.setLow(j, float(q_min[j]))
        bounds.setHigh(j, float(q_max[j]))
    space.setBounds(bounds)
    ss = og.SimpleSetup(space)
    ss.setStateValidityChecker(lambda s: checker.valid(np.fromiter((s[j] for j in range(7)), float, 7)))
    si = ss.getSpaceInformation()
    si.setStateValidityCheckingResolution(0.01)
    start, goal = space.allocState(), space.allocState()
    for j in range(7):
        start[j], goal[j] = float(q_start[j]), float(q_goal[j])
    ss.setStartAndGoalStates(start, goal)
    ss.setPlanner(og.RRTConnect(si))
    if not ss.solve(time_limit) or not ss.haveExactSolutionPath():
        raise TransitFailed("plan_not_found")
    ss.simplifySolution()
    path = ss.getSolutionPath()
    return np.array([[path.getState(i)[j] for j in range(7)] for i in range(path.getStateCount())])


def densify(kin: PandaKinematics, Q: np.ndarray, max_joint_step: float, max_eef_step: float) -> np.ndarray:
    """Q [N, 7] (a path's states) cut into pieces linear in joint space: [M, 7] with M >= N, the first and last
    states kept, no joint moving more than max_joint_step rad and the grip site no more than about max_eef_step m
    (measured at the states) between consecutive rows."""
    pos = kin(torch.as_tensor(Q, dtype=kin.T_world_base.dtype))[:, :3, 3].numpy()
    out = [Q[:1]]
    for a in range(len(Q) - 1):
        dq = np.abs(Q[a + 1] - Q[a]).max() / max_joint_step
        dx = np.linalg.norm(pos[a + 1] - pos[a]) / max_eef_step
        n = max(1, int(np.ceil(max(dq, dx))))
        s = np.arange(1, n + 1)[:, None] / n
        out.append(Q[a] + s * (Q[a + 1] - Q[a]))
    return np.concatenate(out)
