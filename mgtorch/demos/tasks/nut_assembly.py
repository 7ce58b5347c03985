"""The NutAssembly demonstrator: Square's nut placement (`place_nut_on_peg`) twice, the square nut onto the square
peg, then the round nut onto the round peg, with its own speed for each nut and a hesitation between them."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from mgtorch.demos.motion import OPEN, pause
from mgtorch.demos.tasks.square import place_nut_on_peg
from mgtorch.envs.base import ManipulationEnv
from mgtorch.envs.tasks.nut_assembly import ROUND_HANDLE_X
from mgtorch.envs.tasks.square import HANDLE_X


def nut_assembly_script(env: ManipulationEnv, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Square nut, then round nut, each grasped by its handle and lowered over its peg."""
    yield from place_nut_on_peg(env, rng, "nut", "peg", HANDLE_X, rng.uniform(0.012, 0.02))
    yield from pause(env, rng, OPEN)
    yield from place_nut_on_peg(env, rng, "round_nut", "round_peg", ROUND_HANDLE_X, rng.uniform(0.012, 0.02))
