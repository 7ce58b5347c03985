"""Export a robomimic-format file of mgtorch to a LeRobotDataset (v3, the format lerobot 0.4.4 reads).

    python -m mgtorch.data.to_lerobot data/generated/stack_D0_transform/demo.hdf5 data/lerobot/stack_D0
    python -m mgtorch.data.to_lerobot SRC.hdf5 OUT_DIR --repo-id me/stack_D0 --fps 20

One episode per demo, in numeric order (demo_2 before demo_10), one frame per control step, every number float32:

    observation.state              [23]  robot0_eef_pos, robot0_eef_quat (x, y, z, w), robot0_gripper_qpos,
                                         robot0_joint_pos, robot0_joint_vel (proprioception)
    observation.environment_state  [N]   the task's `object` observation (object poses and relative positions)
    observation.images.<camera>    (H, W, 3) for each `obs/<camera>_image` the file holds: an AV1 video
                                   (lerobot's default), or with --images png lossless PNG frames
    action                         [7]   the delta action (position 3, axis-angle 3, gripper)
    next.reward, next.success      [1]   the task's success after the step (reward 1 there); next.done [1]: the
                                         demo's last step
    task                                 the task's instruction (`Task.instruction`)

A two-arm file (env_args type `mgtorch_bimanual`, docs/bimanual.md) has robot0's 23 state values then robot1's
(observation.state [46], names "robot1_eef_pos.x", ...), the 14-D action of both arms (robot0's 7 then robot1's, named
"robot0.dx", ..., "robot1.gripper") and robot_type "bimanual_franka_panda".

fps is the file's control rate (`env_args`' control_hz, 20 Hz). Each feature's `names` list its components
("robot0_eef_pos.x", ...), and `meta/mgtorch.json` records the source file, its demo names in episode order and
its `env_args`. The dataset is written under a hidden temporary name beside OUT_DIR and renamed into place when
complete, so OUT_DIR is never half-written; a killed export leaves only a `.<OUT_DIR>.partial-*` folder.
lerobot is an optional dependency: `pip install -e ".[lerobot]" && pip install --no-deps lerobot==0.4.4`.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import sys
import tempfile
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import h5py
import numpy as np
from tqdm import tqdm

from mgtorch.data.robomimic_io import PathLike, check_finite, list_demos, open_for_reading, validate_dataset
from mgtorch.envs.registry import lookup_task, recorded_task
from mgtorch.errors import ConfigError, DatasetError, MGTorchError

INSTALL_HINT = 'pip install -e ".[lerobot]" && pip install --no-deps lerobot==0.4.4 (README, Install notes)'
IMAGE_SUFFIX = "_image"  # robomimic's camera observation keys: <camera>_image, uint8 (T, H, W, 3)
ENV_STATE_KEY = "object"
ARM_STATE = {  # one arm's proprioception: obs key (after its robot<a>_ prefix) -> its components
    "eef_pos": ("x", "y", "z"),
    "eef_quat": ("qx", "qy", "qz", "qw"),
    "gripper_qpos": ("left", "right"),
    "joint_pos": tuple(f"joint{i}" for i in range(1, 8)),
    "joint_vel": tuple(f"joint{i}" for i in range(1, 8)),
}
ACTION_NAMES = ("dx", "dy", "dz", "drx", "dry", "drz", "gripper")  # one arm's
ROBOT_TYPES = {1: "franka_panda", 2: "bimanual_franka_panda"}  # by number of arms


def state_keys(arms: int = 1) -> dict[str, tuple[str, ...]]:
    """observation.state's obs keys -> their components, robot0's first."""
    return {f"robot{a}_{key}": comps for a in range(arms) for key, comps in ARM_STATE.items()}


def action_names(arms: int = 1) -> list[str]:
    """The action's components: one arm's as they are, two arms' prefixed robot0. / robot1. (robot0's first)."""
    return list(ACTION_NAMES) if arms == 1 else [f"robot{a}.{n}" for a in range(arms) for n in ACTION_NAMES]


STATE_KEYS = state_keys(1)
IMAGE_FORMATS = ("video", "png")
SCALAR_FEATURES = ("next.reward", "next.success", "next.done")  # shape [1]: one number per frame


@dataclass(frozen=True)
class SourceLayout:
    """What an mgtorch file holds, as the export needs it. cameras: camera -> (H, W, 3)."""

    path: Path
    task: str
    arms: int
    instruction: str
    fps: int
    demos: list[str]
    env_state_dim: int
    cameras: dict[str, tuple[int, int, int]]
    env_args: dict[str, Any]


def inspect_source(path: PathLike, fps: int | None = None) -> SourceLayout:
    """Check that ``path`` is a robomimic file written by mgtorch and read its layout (from its first demo; each
    demo is checked again as it is exported)."""
    path = Path(path)
    validate_dataset(path)
    with open_for_reading(path) as f:
        data = f["data"]
        env_args = json.loads(data.attrs["env_args"])
        demos = list_demos(path)
        first = data[demos[0]]["obs"]
        cameras = {k.removesuffix(IMAGE_SUFFIX): tuple(first[k].shape[1:]) for k in first
                   if k.endswith(IMAGE_SUFFIX) and first[k].dtype == np.uint8 and first[k].ndim == 4}
        env_state_dim = int(np.prod(first[ENV_STATE_KEY].shape[1:])) if ENV_STATE_KEY in first else 0
        recorded = recorded_task(env_args)
        if recorded is None:
            raise DatasetError(f"{path} was not written by mgtorch (env_args type {env_args.get('type')!r}, "
                               f"env_name {env_args.get('env_name')!r}); export files that generate.py or "
                               f"record_source_demos wrote, whose env_args name a registered task (type "
                               f"'mgtorch', or 'mgtorch_bimanual' for a two-arm task)")
        task, arms = recorded
        missing = [k for k in (*state_keys(arms), ENV_STATE_KEY) if k not in first]
    if missing:
        raise DatasetError(f"{path}:{demos[0]} has no observation(s) {missing}; regenerate it with mgtorch "
                           f"(python generate.py) so that it carries the full low-dim observation")
    if fps is None:
        fps = env_args.get("env_kwargs", {}).get("control_hz")
        if not isinstance(fps, int) or fps <= 0:
            raise DatasetError(f"{path}: env_args records no control rate (env_kwargs.control_hz); pass --fps")
    elif fps <= 0:
        raise ConfigError(f"--fps must be > 0, got {fps}")
    instruction = lookup_task(task).instruction
    return SourceLayout(path=path, task=task, arms=arms, instruction=instruction or task.replace("_", " "), fps=fps,
                        demos=demos, env_state_dim=env_state_dim, cameras=cameras, env_args=env_args)


def lerobot_features(layout: SourceLayout, images: str = "video") -> dict[str, dict[str, Any]]:
    """The LeRobotDataset features of an export (lerobot's `features` dict: dtype, shape, names); camera frames
    as `images` says: "video" (lerobot's "video" dtype, AV1 MP4 files) or "png" (its "image" dtype, lossless)."""
    state_names = [f"{key}.{c}" for key, comps in state_keys(layout.arms).items() for c in comps]
    actions = action_names(layout.arms)
    features: dict[str, dict[str, Any]] = {
        "observation.state": {"dtype": "float32", "shape": (len(state_names),), "names": state_names},
        "observation.environment_state": {"dtype": "float32", "shape": (layout.env_state_dim,),
                                          "names": [f"{ENV_STATE_KEY}.{i}" for i in range(layout.env_state_dim)]},
        "action": {"dtype": "float32", "shape": (len(actions),), "names": actions},
        "next.reward": {"dtype": "float32", "shape": (1,), "names": None},
        "next.success": {"dtype": "bool", "shape": (1,), "names": None},
        "next.done": {"dtype": "bool", "shape": (1,), "names": None},
    }
    for camera, shape in layout.cameras.items():
        features[f"observation.images.{camera}"] = {"dtype": "video" if images == "video" else "image", "shape": shape,
                                                    "names": ["height", "width", "channels"]}
    return features


def episode_frames(group: h5py.Group, layout: SourceLayout) -> dict[str, np.ndarray]:
    """One demo's frames, feature -> [T, ...] (float32, bool for the flags, uint8 images), checked against the
    layout: every demo must hold the same observations as the first."""
    where = f"{layout.path}:{group.name}"
    obs = group["obs"]
    state = state_keys(layout.arms)
    keys = [*state, ENV_STATE_KEY, *(c + IMAGE_SUFFIX for c in layout.cameras)]
    if missing := [k for k in keys if k not in obs]:
        raise DatasetError(f"{where} lacks obs {missing} that {layout.demos[0]} has; every demo of a file must "
                           f"carry the same observations, regenerate this one")
    T = int(group.attrs["num_samples"])
    frames: dict[str, np.ndarray] = {
        "observation.state": np.concatenate([obs[k][()].reshape(T, -1) for k in state], axis=1),
        "observation.environment_state": obs[ENV_STATE_KEY][()].reshape(T, -1),
        "action": group["actions"][()],
    }
    rewards = group["rewards"][()] if "rewards" in group else np.zeros(T)
    if "dones" in group:
        dones = group["dones"][()]
    else:  # the demo's last step
        dones = np.zeros(T, dtype=np.int64)
        dones[-1] = 1
    frames["next.reward"] = rewards.reshape(T, 1)
    frames["next.success"] = rewards.reshape(T, 1) > 0
    frames["next.done"] = dones.reshape(T, 1).astype(bool)
    for key in ("observation.state", "observation.environment_state", "action", "next.reward"):
        check_finite(frames[key], f"{where} {key}", "repair or drop this demo before exporting it")
        frames[key] = frames[key].astype(np.float32)
    action_dim = len(ACTION_NAMES) * layout.arms
    if frames["observation.environment_state"].shape[1] != layout.env_state_dim \
            or frames["action"].shape[1] != action_dim:
        raise DatasetError(f"{where}: object [{frames['observation.environment_state'].shape[1]}] and actions "
                           f"[{frames['action'].shape[1]}] differ from {layout.demos[0]}'s object "
                           f"[{layout.env_state_dim}] and task {layout.task}'s actions [{action_dim}]; export one "
                           f"task's file at a time")
    for camera in layout.cameras:
        frames[f"observation.images.{camera}"] = obs[camera + IMAGE_SUFFIX][()]
    return frames


def _import_lerobot() -> Any:
    try:
        from lerobot.datasets.lerobot_dataset import LeRobotDataset
    except ImportError as e:
        raise ConfigError(f"the LeRobot export needs lerobot 0.4.4, which is not importable here ({e}); install "
                          f"it with {INSTALL_HINT}") from None
    return LeRobotDataset


def export_lerobot(src: PathLike, out_dir: PathLike, repo_id: str | None = None, fps: int | None = None,
                   images: str = "video", progress: bool = True) -> Path:
    """Write ``src`` (an mgtorch robomimic file) as a LeRobotDataset in ``out_dir`` (which must not exist);
    returns ``out_dir``. ``repo_id`` (default ``local/<out_dir name>``) is the name lerobot loads it under;
    ``images``: camera frames as "video" or "png" (:func:`lerobot_features`)."""
    if images not in IMAGE_FORMATS:
        raise ConfigError(f"images={images!r} is not one of {list(IMAGE_FORMATS)}")
    out_dir = Path(out_dir)
    if out_dir.exists():
        raise ConfigError(f"{out_dir} already exists; remove it or export into a new folder")
    layout = inspect_source(src, fps)
    LeRobotDataset = _import_lerobot()
    os.environ.setdefault("SVT_LOG", "1")  # the AV1 encoder's own log: errors only, not its settings per video
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.partial-", dir=out_dir.parent))
    try:
        root = staging / "dataset"
        dataset = LeRobotDataset.create(
            repo_id or f"local/{out_dir.name}", fps=layout.fps, features=lerobot_features(layout, images),
            root=root, robot_type=ROBOT_TYPES[layout.arms], use_videos=images == "video", video_backend="pyav",
            image_writer_threads=4 if layout.cameras else 0)
        with _quiet_datasets(), open_for_reading(layout.path) as f:
            for name in tqdm(layout.demos, desc=f"LeRobot export {layout.task}", unit="demo", disable=not progress):
                frames = episode_frames(f["data"][name], layout)
                for t in range(len(frames["action"])):
                    dataset.add_frame({key: value[t] for key, value in frames.items()} | {"task": layout.instruction})
                # add_frame takes a [1] feature as a [1] array and save_episode stacks them to [T, 1], which the
                # `datasets` scalar encoder refuses on numpy >= 2.4 (float() of a 1-element array is an error
                # there); lerobot's own [1] features (timestamp, frame_index) are buffered as scalars, so these are
                for key in SCALAR_FEATURES:
                    dataset.episode_buffer[key] = list(frames[key][:, 0])
                dataset.save_episode()
        dataset.finalize()
        provenance = {"source": str(layout.path.resolve()), "episodes": layout.demos, "env_args": layout.env_args}
        (root / "meta" / "mgtorch.json").write_text(json.dumps(provenance, indent=1))
        os.replace(root, out_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return out_dir


@contextlib.contextmanager
def _quiet_datasets():
    """Hide the `datasets` library's per-episode progress bars (ours counts demos) and lerobot's note on bools."""
    try:
        import datasets
    except ImportError:
        yield
        return
    enabled = datasets.is_progress_bar_enabled()
    datasets.disable_progress_bars()
    try:
        with warnings.catch_warnings():  # lerobot's statistics of the bool flags note their cast to uint8
            warnings.filterwarnings("ignore", "Converting input from bool", RuntimeWarning)
            yield
    finally:
        if enabled:
            datasets.enable_progress_bars()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mgtorch.data.to_lerobot", description=__doc__.split("\n")[0])
    parser.add_argument("src", type=Path, help="an mgtorch robomimic-format HDF5 file (demo.hdf5, a source file)")
    parser.add_argument("out_dir", type=Path, help="the dataset folder to create (must not exist)")
    parser.add_argument("--repo-id", default=None, help="the dataset's name for lerobot (default local/<out_dir>)")
    parser.add_argument("--fps", type=int, default=None, help="frames per second (default: the file's control rate)")
    parser.add_argument("--images", choices=IMAGE_FORMATS, default="video",
                        help="camera frames as AV1 videos (default) or lossless PNG frames")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    args = parser.parse_args(argv)
    try:
        out = export_lerobot(args.src, args.out_dir, args.repo_id, args.fps, args.images,
                             progress=not args.no_progress)
    except MGTorchError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"LeRobotDataset written to {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
