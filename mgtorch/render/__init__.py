"""Offscreen rendering of environment rollouts into videos (MuJoCo's renderer, EGL or OSMesa, no display)."""

from mgtorch.render.video import VideoWriter, offscreen_available

__all__ = ["VideoWriter", "offscreen_available"]
