"""Typed configuration of data generation (the schema Hydra composes `conf/generate.yaml` against)."""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from typing import Any

from mgtorch.data.images import ImageStorage
from mgtorch.demos.record import SUCCESS_HOLD_STEPS
from mgtorch.envs.config import TaskConfig
from mgtorch.errors import ConfigError

SEGMENTATIONS = ("signals", "gripper", "file")  # datagen.segmentation (mgtorch/datagen/segmentation.py)
LAUNCHERS = ("local", "ray")  # launcher (ray: mgtorch/datagen/ray_launcher.py)
TRANSITS = ("linear", "plan", "optimize")  # DatagenConfig.transit (mgtorch/datagen/transit.py)
OPTIMIZE_INITS = ("linear", "plan")  # DatagenConfig.optimize_init


@dataclass
class DatagenConfig:
    """MimicGen's generation knobs (defaults from the paper's code; see shared/REFERENCE.md)."""

    selection: str = "nearest_neighbor_object"  # random | nearest_neighbor_object | nearest_neighbor_robot_distance
    nn_k: int = 3
    select_pos_weight: float = 1.0
    select_rot_weight: float = 1.0
    select_src_per_subtask: bool = False
    # per-subtask boundary offset ranges; null keeps the task's own (e.g. (10, 20), last (0, 0))
    subtask_term_offset_range: list[list[int]] | None = None
    num_interpolation_steps: int = 5
    num_fixed_steps: int = 0
    interpolate_from_last_target: bool = True  # False: from the measured end-effector pose
    transit_noise: float = 0.0  # action noise during interpolation (0: none)
    action_noise: float = 0.05  # Gaussian sigma on the 6 arm action dims
    stop_on_success: bool = True  # end an attempt once it has succeeded (false: execute every segment to its end)
    # steps an attempt goes on after its first success before it ends (robosuite's human demos go on 10, so the
    # data show the release); it also applies to source demos recorded by the scripted demonstrator
    # (data/source/<task>_D0_hold<N>.hdf5; N = 0: <task>_D0.hdf5, demos that end on the first success)
    success_hold_steps: int = SUCCESS_HOLD_STEPS
    abort_on_constraint: bool = False  # abort as soon as a subtask's held object slips (DynaMimicGen)
    # use the task's declared object symmetries (Task.symmetries): of an n-fold symmetric object's equivalent
    # frames, select and transform against the one closest to the source's (false: MimicGen's plain frames)
    object_symmetry: bool = True
    max_steps: int = 0  # per attempt; 0: the task's horizon
    # where the source demos' subtask boundaries come from (mgtorch/datagen/segmentation.py): signals (the
    # datagen_info termination signals, MimicGen's rule), gripper (the gripper command's close/open events) or
    # file (boundaries_file: one line per demo, "demo_0: 57 120")
    segmentation: str = "signals"
    boundaries_file: str = ""
    # two-arm tasks: declared (each subtask's own parallel / coordination / sequential type) or parallel (every
    # subtask parallel: the ablation of the types); mgtorch/datagen/bimanual.py
    subtask_types: str = "declared"
    # transit to each segment's first pose (docs/transit.md): linear (MimicGen's interpolation) | plan (OMPL,
    # collision-free; needs the [plan] extra) | optimize (joint-space trajectory optimisation through the kinematics)
    transit: str = "linear"
    plan_time: float = 2.0  # s a plan may search before the attempt is aborted (transit=plan)
    # transit=optimize's initialisations: linear (the straight transit and its lifted / sideways variants) | plan
    # (OMPL's path first, then those; needs the [plan] extra); docs/transit.md
    optimize_init: str = "linear"
    # start each segment at its first target within this many metres (horizontally) of its reference object, so
    # the free-space motion before it is transit (SkillMimicGen's skill segments); 0: the whole segment (MimicGen)
    skill_radius: float = 0.0
    # IK of every adapted target before a segment executes; an unreachable one ends the attempt (stats: aborted)
    feasibility: bool = False

    def __post_init__(self) -> None:
        checks = {
            "nn_k": self.nn_k >= 1,
            "select_pos_weight": self.select_pos_weight >= 0,
            "select_rot_weight": self.select_rot_weight >= 0,
            "num_interpolation_steps": self.num_interpolation_steps >= 0,
            "num_fixed_steps": self.num_fixed_steps >= 0,
            "transit_noise": self.transit_noise >= 0,
            "action_noise": 0 <= self.action_noise <= 1,
            "max_steps": self.max_steps >= 0,
            "success_hold_steps": self.success_hold_steps >= 0,
            "plan_time": self.plan_time > 0,
            "skill_radius": self.skill_radius >= 0,
        }
        for key, ok in checks.items():
            if not ok:
                raise ConfigError(f"datagen.{key}={getattr(self, key)} is out of range")
        if self.subtask_types not in ("declared", "parallel"):
            raise ConfigError(f"datagen.subtask_types={self.subtask_types!r} is not one of ['declared', 'parallel']")
        if self.transit not in TRANSITS:
            raise ConfigError(f"datagen.transit={self.transit!r} is not one of {list(TRANSITS)}")
        if self.optimize_init not in OPTIMIZE_INITS:
            raise ConfigError(f"datagen.optimize_init={self.optimize_init!r} is not one of {list(OPTIMIZE_INITS)}")
        # OMPL is an extra: say so now, not at the first attempt's first transit
        if self.transit == "plan" or (self.transit == "optimize" and self.optimize_init == "plan"):
            from mgtorch.datagen.planning import require_ompl

            require_ompl()
        if self.subtask_term_offset_range is not None:
            for r in self.subtask_term_offset_range:
                if len(r) != 2 or r[0] > r[1] or r[0] < 0:
                    raise ConfigError(f"datagen.subtask_term_offset_range entries must be [lo, hi] with "
                                      f"0 <= lo <= hi, got {r}")
            if tuple(self.subtask_term_offset_range[-1]) != (0, 0):
                raise ConfigError("datagen.subtask_term_offset_range: the last subtask's range must be [0, 0]")
        if self.segmentation not in SEGMENTATIONS:
            raise ConfigError(f"datagen.segmentation={self.segmentation!r} is not one of {list(SEGMENTATIONS)}")
        if (self.segmentation == "file") != bool(self.boundaries_file):
            raise ConfigError("datagen.boundaries_file is needed with datagen.segmentation=file and only there; "
                              f"got segmentation={self.segmentation!r}, boundaries_file={self.boundaries_file!r}")


# frames adapt=dmp may integrate its DMP in (mgtorch/adapt/dmp_adapter.py)
DMP_FRAMES = ("object", "world")


@dataclass
class AdaptConfig:
    name: str = "transform"
    # adapt=dmp only. object: the DMP runs in the reference object's frame and its output follows the object's
    # current pose (a moving object carries the whole motion along); world: DynaMimicGen's form, the DMP runs in the
    # world frame towards the goal g(t) = T_obj(t) @ T_obj_src^-1 @ T_src[-1], so a moving goal bends the motion
    frame: str = "object"

    def __post_init__(self) -> None:
        if self.frame not in DMP_FRAMES:
            raise ConfigError(f"adapt.frame={self.frame!r} is not one of {list(DMP_FRAMES)}")


CAMERA_RENDER = ("kept", "attempt")  # GenerateConfig.camera_render


@dataclass
class GenerateConfig:
    task: TaskConfig = field(default_factory=TaskConfig)
    adapt: AdaptConfig = field(default_factory=AdaptConfig)
    datagen: DatagenConfig = field(default_factory=DatagenConfig)
    # source HDF5; "" -> data/source/<task>_D0_hold<N>.hdf5, N = datagen.success_hold_steps (<task>_D0.hdf5 for
    # N = 0), recorded with the scripted demonstrator if missing
    source: str = ""
    # the style of the demonstrator that records a missing source: "clean" (the task's own) or another the task
    # offers ("varied" for square: a teleoperator's spread; mgtorch/demos/scripted.py STYLED); its file is
    # data/source/<task>_D0_hold<N>_<style>.hdf5
    source_style: str = "clean"
    num_source_demos: int = 10
    num_demos: int = 100  # successes wanted (guarantee=True) or attempts (guarantee=False)
    guarantee: bool = True
    max_attempts: int = 0  # 0: 20 x num_demos
    workers: int = 1
    # local: attempts run here (workers > 1: in worker processes); ray: on the Ray cluster at ray_address ("auto":
    # the one `ray start` runs on this machine, or host:port; "local": a Ray started for this run alone) in
    # ray_workers actors (0: one per CPU of the cluster). docs/cluster.md
    launcher: str = "local"
    ray_address: str = "auto"
    ray_workers: int = 0
    seed: int = 0
    out: str = ""  # "" -> data/generated/<task>_<variant>_<adapt>
    keep_failed: bool = False
    resume: bool = False
    progress: bool = True
    # measure joint speeds, torques, limit violations, penetration and table forces at every physics step of every
    # attempt while it runs, and count the kept demos' into stats.json (mgtorch/datagen/validity.py); the physics
    # then steps one step at a time, with a few copies per step: Stack D0 generation takes about 1.2x the time.
    # false: not measured (`python -m mgtorch.datagen.validity <out>/demo.hdf5` gives the same numbers later)
    physical_validity: bool = True
    # a successful attempt whose arm went past Franka's joint speed, torque or range limits at any physics step, or
    # pressed into the table with more than 100 N (validity.TABLE_FORCE_LIMIT), is not kept: the real robot's
    # reflexes would have stopped it there. Counted in stats.json (`num_over_limits`,
    # `over_limits` by limit). It decides on physical_validity's measurement: with physical_validity=false nothing
    # is measured and nothing is rejected
    reject_over_limits: bool = True
    # camera observations (docs/cameras.md): obs/<camera>_image uint8 (T, H, W, 3) for each camera named here, at
    # camera_size (an int: square; or [height, width]); none: a low-dim file, as without these fields
    cameras: list[str] = field(default_factory=list)
    camera_size: Any = 84
    # kept: frames rendered from a stored demo's recorded states once it is kept (failed attempts render
    # nothing); attempt: every step of every attempt renders as it runs. The files are the same
    camera_render: str = "kept"
    image_compression: str = "gzip"  # gzip | lzf | none (mgtorch/data/images.py)
    image_next_obs: bool = False  # also store next_obs/<camera>_image (robomimic's hdf5_load_next_obs)

    @property
    def image_storage(self) -> ImageStorage:
        return ImageStorage(self.image_compression, self.image_next_obs)

    def __post_init__(self) -> None:
        checks = {
            "num_source_demos": self.num_source_demos >= 1,
            "num_demos": self.num_demos >= 1,
            "max_attempts": self.max_attempts >= 0,
            "workers": 1 <= self.workers <= 64,
            "ray_workers": self.ray_workers >= 0,
            "seed": self.seed >= 0,
        }
        for key, ok in checks.items():
            if not ok:
                raise ConfigError(f"{key}={getattr(self, key)} is out of range")
        if self.camera_render not in CAMERA_RENDER:
            raise ConfigError(f"camera_render={self.camera_render!r} is not one of {list(CAMERA_RENDER)}")
        self.image_storage  # noqa: B018  (validates image_compression)
        if self.launcher not in LAUNCHERS:
            raise ConfigError(f"launcher={self.launcher!r} is not one of {list(LAUNCHERS)}")
        if self.launcher == "ray" and importlib.util.find_spec("ray") is None:
            raise ConfigError("launcher=ray needs Ray: pip install -e '.[ray]' (docs/cluster.md)")
