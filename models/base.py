"""The policy interface every registered policy implements, and the config fields they share.

Batch layout (what a training dataset hands to ``compute_loss``)::

    batch["obs"]:     [B, T_obs, obs_dim] float, raw dataset units (the policy normalises internally)
    batch["actions"]: [B, T,     action_dim] float, raw dataset units (robomimic actions lie in [-1, 1])

A dataset reads the window it must sample from the config alone:

* ``cfg.seq_len``     -- consecutive steps per sample (``T`` above, also for ``obs``),
* ``cfg.n_obs_steps`` -- how many leading observation steps of the window the policy reads,
* ``cfg.pad_before`` / ``cfg.pad_after`` -- how many steps a window may hang over the start / end of a
  demonstration (filled by repeating the first / last step), as robomimic's ``SequenceDataset`` and
  diffusion_policy's ``SequenceSampler`` do.

Image policies (``models/image_policies.py``) take the same low-dim ``batch["obs"]`` (their proprioception keys)
plus one uint8 entry per camera, ``batch["<camera>_image"]: [B, T_img, H, W, 3]`` (the first ``n_obs_steps``
steps of the window); in closed loop their ``act`` takes the dict ``{"obs": [B, obs_dim], "<camera>_image":
[B, H, W, 3], ...}``. An :class:`~models.vision.ImageObsEncoder` turns them into features beside the normalised
low-dim observation (:meth:`PolicyBase.encode_obs`); without one the features are that observation.

Closed loop, a rollout calls ``reset()`` at the start of every episode and then ``act(obs)`` once per control
step; the policy keeps its own RNN state, observation history and action-chunk queue. After every optimiser
step the trainer calls ``after_optimizer_step()`` (EMA update for diffusion, no-op otherwise).

The observation and action :class:`~models.normalizer.Normalizer` live on the policy next to (not inside) the
network, so ``policy.state_dict()`` alone is enough to roll a checkpoint out.
"""

from __future__ import annotations

import dataclasses
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar, TypeVar

import torch
from torch import nn

from mgtorch.errors import ConfigError, DatasetError
from models.normalizer import NORM_MODES, Normalizer

OPTIMIZERS = ("adam", "adamw")
LR_SCHEDULES = ("constant", "cosine")
# Heads are tanh-bounded, so the action normaliser must map the data into [-1, 1] (or leave it there).
ACTION_NORM_MODES = ("min_max", "identity")
# A policy's observation: low-dim [..., obs_dim], or for image policies a dict of it ("obs") and camera frames
Observation = torch.Tensor | dict[str, torch.Tensor]
# what the actions are (mgtorch/training/actions.py): the dataset's delta actions, or absolute controller targets
ACTION_SPACES = ("delta", "absolute")


# ---------------------------------------------------------------------------------------------------------
# Config validation helpers: every message names the dataclass and the field.


def _fail(cfg: Any, name: str, what: str) -> None:
    raise ConfigError(f"{type(cfg).__name__}.{name} {what}, got {getattr(cfg, name)!r}")


def check_int(cfg: Any, name: str, low: int = 1) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        _fail(cfg, name, f"must be an integer >= {low}")


def check_float(cfg: Any, name: str, low: float = 0.0, high: float = float("inf"), low_open: bool = False) -> None:
    value = getattr(cfg, name)
    if isinstance(value, bool) or not isinstance(value, int | float):
        _fail(cfg, name, "must be a number")
    if value < low or value > high or (low_open and value == low):
        bracket = "(" if low_open else "["
        _fail(cfg, name, f"must lie in {bracket}{low}, {high}]")


def check_choice(cfg: Any, name: str, choices: Sequence[str]) -> None:
    if getattr(cfg, name) not in choices:
        _fail(cfg, name, f"must be one of {list(choices)}")


def check_int_tuple(cfg: Any, name: str) -> None:
    """Coerce a sequence (list, Hydra ListConfig) to a non-empty tuple of positive ints, in place."""
    value = getattr(cfg, name)
    try:
        value = tuple(value)
    except TypeError:
        value = ()
    if (
        not value
        or isinstance(getattr(cfg, name), str)
        or any(isinstance(v, bool) or not isinstance(v, int) or v < 1 for v in value)
    ):
        _fail(cfg, name, "must be a non-empty sequence of positive integers")
    setattr(cfg, name, value)


@dataclasses.dataclass
class PolicyConfig:
    """Fields every policy config has: optimisation and normalisation settings.

    Concrete configs add their network sizes and set ``seq_len`` / ``n_obs_steps`` (fields or properties).
    """

    # Fields that change only how a trained policy acts, not its network or training: a checkpoint may be
    # evaluated with other values (PolicyBase.set_inference, `train.py mode=eval ++policy.overrides.<field>=`).
    INFERENCE_FIELDS: ClassVar[tuple[str, ...]] = ()

    lr: float = 1e-4
    optimizer: str = "adam"
    weight_decay: float = 0.0
    betas: tuple[float, float] = (0.9, 0.999)
    lr_schedule: str = "constant"
    lr_warmup_steps: int = 0
    obs_norm: str = "mean_std"
    action_norm: str = "min_max"
    action_space: str = "delta"  # delta | absolute (controller target poses; mgtorch/training/actions.py)
    # the low-dim observation keys read, concatenated in this order; (): the task's (Task.obs_keys), which the
    # trainer writes here before training, so a checkpoint names the keys it reads
    obs_keys: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_float(self, "lr", 0.0, 1.0, low_open=True)
        check_choice(self, "optimizer", OPTIMIZERS)
        check_float(self, "weight_decay", 0.0, 1.0)
        self.betas = tuple(self.betas)
        if len(self.betas) != 2 or not all(isinstance(b, int | float) and 0.0 <= b < 1.0 for b in self.betas):
            _fail(self, "betas", "must be two numbers in [0, 1)")
        check_choice(self, "lr_schedule", LR_SCHEDULES)
        check_int(self, "lr_warmup_steps", low=0)
        check_choice(self, "obs_norm", NORM_MODES)
        check_choice(self, "action_norm", ACTION_NORM_MODES)
        check_choice(self, "action_space", ACTION_SPACES)
        keys = tuple(self.obs_keys) if not isinstance(self.obs_keys, str) else (None,)
        if not all(isinstance(k, str) and k for k in keys) or len(set(keys)) != len(keys):
            _fail(self, "obs_keys", "must be a list of distinct observation key names")
        self.obs_keys = keys
        if self.action_space == "absolute" and self.action_norm == "identity":
            _fail(self, "action_norm", "must be min_max with action_space=absolute (target positions and rotations "
                                       "are not in [-1, 1])")

    # Window defaults (robomimic SequenceDataset: no frame stacking, sequences padded at the end).
    @property
    def pad_before(self) -> int:
        return 0

    @property
    def pad_after(self) -> int:
        return self.seq_len - 1  # type: ignore[attr-defined]


C = TypeVar("C", bound=PolicyConfig)


def config_from_dict(config_cls: type[C], values: dict[str, Any]) -> C:
    """Build ``config_cls(**values)``; an unknown key raises :class:`ConfigError` naming it."""
    known = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown} for {config_cls.__name__}; known keys are {sorted(known)}")
    return config_cls(**values)


class PolicyBase(nn.Module, ABC):
    """A policy: normalisers + a network composed of encoder, backbone and head.

    Subclasses implement ``compute_loss``, ``reset`` and ``act``; see the module docstring for shapes.
    """

    cfg: PolicyConfig

    def __init__(self, cfg: PolicyConfig, obs_dim: int, action_dim: int, obs_encoder: nn.Module | None = None) -> None:
        """``obs_encoder``: an image encoder (:class:`~models.vision.ImageObsEncoder`), or None for low-dim."""
        super().__init__()
        if obs_dim < 1 or action_dim < 1:
            raise ConfigError(f"obs_dim and action_dim must be >= 1, got {obs_dim} and {action_dim}")
        self.cfg = cfg
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.obs_normalizer = Normalizer(obs_dim, cfg.obs_norm)
        self.action_normalizer = Normalizer(action_dim, cfg.action_norm)
        self.obs_encoder = obs_encoder
        self.feature_dim = obs_encoder.out_dim if obs_encoder is not None else obs_dim

    # --- the interface -------------------------------------------------------------------------------
    @abstractmethod
    def compute_loss(self, batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        """Training loss of a batch (module docstring layout); returns ``{"loss": scalar, ...}``."""

    @abstractmethod
    def reset(self) -> None:
        """Forget the episode: RNN state, observation history, queued actions."""

    @abstractmethod
    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        """One closed-loop step: ``obs [B, obs_dim]`` (raw) -> ``actions [B, action_dim]`` (raw, in range)."""

    def after_optimizer_step(self) -> None:
        """Called by the trainer after every ``optimizer.step()``; e.g. updates EMA weights."""

    def set_inference(self, changes: dict[str, Any]) -> None:
        """Act with other values of the config's ``INFERENCE_FIELDS`` (validated as the config validates them);
        any other field raises :class:`ConfigError`, since the trained weights fix it."""
        allowed = type(self.cfg).INFERENCE_FIELDS
        fixed = sorted(set(changes) - set(allowed))
        if fixed:
            raise ConfigError(f"{type(self.cfg).__name__} field(s) {fixed} are fixed by the trained checkpoint; "
                              f"evaluation can change only {list(allowed)}")
        self.cfg = dataclasses.replace(self.cfg, **changes)
        self._inference_changed()
        self.reset()

    def _inference_changed(self) -> None:
        """Called after :meth:`set_inference` replaced ``self.cfg``; rebuild what depends on those fields."""

    @property
    def cameras(self) -> tuple[str, ...]:
        """The cameras the policy reads (rollouts render them); () for a low-dim policy."""
        return tuple(getattr(self.cfg, "cameras", ()))

    # --- shared helpers ------------------------------------------------------------------------------
    def fit_normalizers(self, obs: torch.Tensor, actions: torch.Tensor) -> None:
        """Fit both normalisers on dataset tensors ``obs [..., obs_dim]``, ``actions [..., action_dim]``."""
        self.obs_normalizer.fit(obs)
        self.action_normalizer.fit(actions)

    def encode_obs(self, obs: Observation, encoder: nn.Module | None = None) -> torch.Tensor:
        """Raw ``obs [..., obs_dim]`` (image policies: the dict of it and the frames) -> ``[..., feature_dim]``:
        the normalised observation, with the image features after it. ``encoder``: another copy of the image
        encoder to run (the EMA one at inference), default ``self.obs_encoder``."""
        encoder = encoder if encoder is not None else self.obs_encoder
        if encoder is None:
            return self.obs_normalizer.normalize(obs)  # type: ignore[arg-type]
        return encoder(self.obs_normalizer.normalize(obs["obs"]), obs)  # type: ignore[index]

    def _encoded_batch(self, batch: dict[str, torch.Tensor], obs_steps: int | None = None
                       ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(features [B, T_obs, feature_dim], normalised actions [B, T, A])`` of a training batch; ``obs_steps``:
        encode only the window's first steps (the frames a dataset gathers, ``n_obs_steps`` of them)."""
        obs, actions = batch["obs"], batch["actions"]
        if obs.ndim != 3 or obs.shape[-1] != self.obs_dim:
            raise DatasetError(f"batch['obs'] must be [B, T, {self.obs_dim}], got {list(obs.shape)}")
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            raise DatasetError(f"batch['actions'] must be [B, T, {self.action_dim}], got {list(actions.shape)}")
        obs = obs[:, :obs_steps]
        inputs: Observation = obs
        if self.obs_encoder is not None:
            inputs = {"obs": obs, **{k: v[:, :obs_steps] for k, v in batch.items() if k.endswith("_image")}}
        return self.encode_obs(inputs), self.action_normalizer.normalize(actions)

    def _check_obs(self, obs: Observation) -> None:
        low_dim = obs.get("obs") if isinstance(obs, dict) else obs
        if isinstance(obs, dict) != (self.obs_encoder is not None) or low_dim is None:
            what = "a dict of 'obs' and camera frames" if self.obs_encoder is not None else "a tensor"
            raise DatasetError(f"act() of {type(self).__name__} takes {what}, got {type(obs).__name__}")
        if low_dim.ndim != 2 or low_dim.shape[-1] != self.obs_dim:
            raise DatasetError(f"act() takes obs [B, {self.obs_dim}], got {list(low_dim.shape)}")

    def _to_action(self, normalized: torch.Tensor) -> torch.Tensor:
        # Clamp before unnormalising so that min/max actions stay inside the range seen in the data.
        return self.action_normalizer.unnormalize(normalized.clamp(-1.0, 1.0))


def map_obs(fn: Callable[[torch.Tensor], torch.Tensor], obs: Observation) -> Observation:
    """``fn`` applied to the tensor, or to every tensor of an image policy's observation dict."""
    return {k: fn(v) for k, v in obs.items()} if isinstance(obs, dict) else fn(obs)


def stack_obs(history: Sequence[Observation]) -> Observation:
    """Observations ``[B, ...]`` (oldest first) -> ``[B, len(history), ...]``."""
    if isinstance(history[0], dict):
        return {k: torch.stack([h[k] for h in history], dim=1) for k in history[0]}  # type: ignore[index]
    return torch.stack(list(history), dim=1)  # type: ignore[arg-type]


def obs_batch_size(obs: Observation) -> int:
    return int((obs["obs"] if isinstance(obs, dict) else obs).shape[0])
