"""What the tests share about the shipped tasks' scenes: the flat `object` observation layout, and a helper that
places a free body by hand (not a test module itself)."""

from __future__ import annotations

# task -> (size, object -> (index of its position, index of its (x, y, z, w) quaternion))
OBJECT_OBS = {
    "nut_assembly": (20, {"nut": (0, 3), "round_nut": (10, 13)}),
    "stack": (23, {"cubeA": (0, 3), "cubeB": (7, 10)}),
    "square": (20, {"nut": (0, 3), "peg": (10, 13)}),
    "threading": (20, {"needle": (0, 3), "tripod": (10, 13)}),
    "three_piece_assembly": (30, {"base": (0, 3), "piece_1": (10, 13), "piece_2": (20, 23)}),
}


def place_body(env, body: str, pos, yaw: float = 0.0) -> None:
    """Write a free body's pose (position [3], rotation `yaw` about world z) and zero its velocity: the hand-built
    states the success-predicate tests check."""
    import mujoco
    import numpy as np

    m, d = env.model, env.data
    j = m.body(body).jntadr[0]
    assert m.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE
    a, v = m.jnt_qposadr[j], m.jnt_dofadr[j]
    d.qpos[a:a + 3] = pos
    d.qpos[a + 3:a + 7] = (np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2))
    d.qvel[v:v + 6] = 0.0
