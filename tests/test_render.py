"""Rollout videos: a short scripted rollout rendered offscreen and encoded to MP4, read back with imageio's
ffmpeg reader (frame count and size), and the frames really show the scene changing as the robot moves."""

from __future__ import annotations

import numpy as np
import pytest

from mgtorch.envs.base import ManipulationEnv
from mgtorch.errors import ConfigError
from mgtorch.render import VideoWriter, offscreen_available

OK, WHY = offscreen_available()
needs_gl = pytest.mark.skipif(not OK, reason=f"no offscreen GL here ({WHY})")


@needs_gl
def test_rollout_video_round_trip(tmp_path) -> None:
    import imageio.v2 as imageio

    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    path = tmp_path / "rollout.mp4"
    frames = []
    with VideoWriter(path, env, width=160, height=120) as video:
        frames.append(video.capture(env))
        for _ in range(12):
            env.step(np.array([0.0, 0.0, -1.0, 0.0, 0.0, 0.0, 1.0]))  # move down, close the gripper
            frames.append(video.capture(env))
    assert path.exists() and not path.with_name("rollout.partial.mp4").exists()
    back = [f for f in imageio.get_reader(path, format="FFMPEG")]
    assert len(back) == 13 and back[0].shape == (120, 160, 3)
    # lossy codec: the decoded first frame matches the rendered one closely, and the arm visibly moved
    assert np.abs(back[0].astype(float) - frames[0]).mean() < 8.0
    assert np.abs(frames[-1].astype(float) - frames[0]).mean() > 1.0


@needs_gl
def test_unknown_camera_names_the_cameras(tmp_path) -> None:
    env = ManipulationEnv(task="stack", variant="D0")
    env.reset(seed=0)
    with pytest.raises(ConfigError, match="camera 'nope'.*agentview"):
        VideoWriter(tmp_path / "x.mp4", env, camera="nope")
    assert not list(tmp_path.iterdir())
