"""Image policies: robomimic's image BC-RNN-GMM and Diffusion Policy's image (hybrid) variant.

Each is the low-dim policy of the same family with an :class:`~models.vision.ImageObsEncoder` in front: one
ResNet-18 + spatial-softmax encoder per camera, features concatenated after the normalised proprioception (eef
position, eef quaternion, gripper joints of every arm of the task: ``Task.proprio_keys``). The networks, heads,
losses and samplers are those of ``models/bc_rnn.py`` and ``models/diffusion.py``.

- ``bc_rnn_image`` (robomimic's image BC-RNN, as MimicGen trains it): BatchNorm ResNet-18, pixels in [0, 1],
  LSTM 2 x 1000, GMM 5 modes, Adam 1e-4, sequences of 10 (batch 16: conf/policy/bc_rnn_image.yaml).
- ``diffusion_image`` (Diffusion Policy's ``diffusion_unet_hybrid_image``): GroupNorm ResNet-18, pixels in
  [-1, 1], U-Net (512, 1024, 2048) with step embedding 128, 2 observation steps, EMA over encoder and U-Net.

Both crop 76 x 76 from 84 x 84 frames (crop_size 0 keeps that ratio at other sizes): random in training, centred
at evaluation. ``image_size`` 0 means the dataset's: the trainer sets it from the file before it builds the
policy, so a checkpoint's config records the size it was trained at and rollouts render at that size.
"""

from __future__ import annotations

import dataclasses

from mgtorch.errors import ConfigError
from models.base import _fail, check_choice, check_int
from models.bc_rnn import BCRNNConfig, BCRNNPolicy
from models.diffusion import DiffusionConfig, DiffusionPolicy
from models.vision import PIXEL_RANGES, TRUNK_NORMS, ImageObsEncoder

DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
CROP_RATIO = 76 / 84  # robomimic's and Diffusion Policy's crop of 84 x 84 frames


def _check_names(cfg: object, name: str) -> None:
    """Coerce a sequence of names (list, Hydra ListConfig) to a non-empty tuple of distinct strings, in place."""
    value = getattr(cfg, name)
    names = tuple(value) if not isinstance(value, str) else ()
    if not names or not all(isinstance(n, str) and n for n in names) or len(set(names)) != len(names):
        _fail(cfg, name, "must be a non-empty list of distinct names")
    setattr(cfg, name, names)


@dataclasses.dataclass
class VisionConfig:
    """The image fields both image policies add (a mixin ahead of the low-dim config in the bases)."""

    cameras: tuple[str, ...] = DEFAULT_CAMERAS
    image_size: int = 0  # H = W of the frames; 0: the dataset's (set by the trainer)
    crop_size: int = 0  # 0: round(image_size * 76 / 84)
    # the low-dim keys beside the images; (): the task's proprioception (Task.proprio_keys: every arm's eef position,
    # eef quaternion and gripper joints), which the trainer writes here before training
    obs_keys: tuple[str, ...] = ()
    trunk_norm: str = "batch"  # batch | group (every BatchNorm -> GroupNorm(C // 16, C))
    pixel_range: str = "unit"  # unit: [0, 1] | symmetric: [-1, 1]
    num_kp: int = 32
    feature_dim: int = 64

    def __post_init__(self) -> None:
        super().__post_init__()  # type: ignore[misc]  # the low-dim config after this mixin in the bases
        _check_names(self, "cameras")
        check_int(self, "image_size", low=0)
        check_int(self, "crop_size", low=0)
        if self.image_size and self.crop_size > self.image_size:
            _fail(self, "crop_size", f"must be <= image_size ({self.image_size})")
        check_choice(self, "trunk_norm", TRUNK_NORMS)
        check_choice(self, "pixel_range", tuple(PIXEL_RANGES))
        check_int(self, "num_kp")
        check_int(self, "feature_dim")

    @property
    def crop(self) -> int:
        """The crop side in pixels."""
        return self.crop_size or max(1, round(self.image_size * CROP_RATIO))


def image_encoder(cfg: VisionConfig, obs_dim: int) -> ImageObsEncoder:
    """The per-camera encoders ``cfg`` describes, after ``obs_dim`` proprioception values."""
    if not cfg.image_size:
        raise ConfigError(f"{type(cfg).__name__}.image_size is 0 (the dataset's): the trainer sets it from the "
                          f"file; to build the policy by hand pass image_size=<frame side in pixels>")
    return ImageObsEncoder(cfg.cameras, obs_dim, image_size=cfg.image_size, crop_size=cfg.crop,
                           norm=cfg.trunk_norm, pixel_range=cfg.pixel_range, num_kp=cfg.num_kp,
                           feature_dim=cfg.feature_dim)


@dataclasses.dataclass
class BCRNNImageConfig(VisionConfig, BCRNNConfig):
    """robomimic image BC-RNN-GMM: LSTM 2 x 1000, sequence 10, GMM 5 modes, Adam 1e-4 (batch 16)."""

    rnn_hidden_dim: int = 1000
    lr: float = 1e-4


class BCRNNImagePolicy(BCRNNPolicy):
    """:class:`BCRNNPolicy` over the features of :func:`image_encoder` (frames of every step of the window)."""

    cfg: BCRNNImageConfig

    def __init__(self, cfg: BCRNNImageConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, image_encoder(cfg, obs_dim))


@dataclasses.dataclass
class DiffusionImageConfig(VisionConfig, DiffusionConfig):
    """Diffusion Policy's hybrid image policy: GroupNorm ResNet-18, pixels in [-1, 1], U-Net (512, 1024, 2048),
    step embedding 128; the rest as the low-dim defaults (DDPM 100 training steps, EMA, AdamW 1e-4)."""

    trunk_norm: str = "group"
    pixel_range: str = "symmetric"
    down_dims: tuple[int, ...] = (512, 1024, 2048)
    diffusion_step_embed_dim: int = 128


class DiffusionImagePolicy(DiffusionPolicy):
    """:class:`DiffusionPolicy` conditioned on the features of the first ``n_obs_steps`` frames."""

    cfg: DiffusionImageConfig

    def __init__(self, cfg: DiffusionImageConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, image_encoder(cfg, obs_dim))
