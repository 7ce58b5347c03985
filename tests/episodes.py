"""Small synthetic robomimic episodes shared by the test modules (not a test module itself)."""

from __future__ import annotations

import numpy as np

from mgtorch.data.robomimic_io import Episode

ENV_ARGS = {"env_name": "Stack", "type": 1, "env_kwargs": {"control_freq": 20, "robots": ["Panda"]}}


def make_episode(
    seed: int, T: int | None = None, *, next_obs: bool = False, initial: bool = False
) -> Episode:
    """A small episode whose every array depends on seed, so mix-ups between demos show."""
    rng = np.random.default_rng(seed)
    T = T or int(rng.integers(3, 8))
    obs = {
        "robot0_eef_pos": rng.normal(size=(T, 3)).astype(np.float32),
        "agentview_image": rng.integers(0, 255, size=(T, 4, 4, 3), dtype=np.uint8),
    }
    dones = np.zeros(T, dtype=np.int64)
    dones[-1] = 1
    return Episode(
        actions=rng.uniform(-1, 1, size=(T, 7)),
        states=rng.normal(size=(T, 10)),
        obs=obs,
        rewards=rng.uniform(size=T),
        dones=dones,
        datagen_info={
            "eef_pose": np.tile(np.eye(4), (T, 1, 1)),
            "object_poses/cubeA": rng.normal(size=(T, 4, 4)),
            "object_poses/cubeB": rng.normal(size=(T, 4, 4)),
        },
        next_obs={k: v + 1 for k, v in obs.items()} if next_obs else None,
        attrs={"src_demo_index": seed % 3, "seed": seed, "adapt": "dmp"},
        initial_state=rng.normal(size=10) if initial else None,
    )
