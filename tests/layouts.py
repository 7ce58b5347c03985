"""The shipped tasks' flat `object` observation as the tests read it (not a test module itself)."""

from __future__ import annotations

# task -> (size, object -> (index of its position, index of its (x, y, z, w) quaternion))
OBJECT_OBS = {
    "nut_assembly": (20, {"nut": (0, 3), "round_nut": (10, 13)}),
    "stack": (23, {"cubeA": (0, 3), "cubeB": (7, 10)}),
    "square": (20, {"nut": (0, 3), "peg": (10, 13)}),
    "threading": (20, {"needle": (0, 3), "tripod": (10, 13)}),
    "three_piece_assembly": (30, {"base": (0, 3), "piece_1": (10, 13), "piece_2": (20, 23)}),
}
