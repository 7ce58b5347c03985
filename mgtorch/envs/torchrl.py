"""A TorchRL environment over any registered task: `ManipulationEnv` (a two-arm task's `BimanualEnv`) behind
torchrl's `EnvBase`.

    env = make_torchrl_env("stack", "D0")
    env.set_seed(0)                       # the next reset is ManipulationEnv.reset(seed=0), then 1, 2, ...
    rollout = env.rollout(400, policy)    # a TensorDict [T] of observations, actions, rewards, done flags
    batched = ParallelEnv(4, EnvCreator(partial(make_torchrl_env, "square", "D1")))

Specs come from the task: every observation key of the environment's `observation()` (its size read from the
environment built for the task and variant; `<camera>_image` keys are uint8 [H, W, 3]) plus `success`, in one
`Composite`; the 7-D delta action (mgtorch/envs/controller.py; a two-arm task's 14-D, robot0's then robot1's)
`Bounded` in [-1, 1]; reward [1] (1 at success, as ManipulationEnv's); `terminated` at success, `truncated` at
the horizon (the task's `horizon` unless given), `done` either. The simulator steps in float64; observations are
cast to `obs_dtype` (float32 by default, what TorchRL's modules expect; float64 gives the environment's values
exactly).

Seeding: `set_seed(s)` makes the next resets scenes s, s + 1, s + 2, ... (each `ManipulationEnv.reset(seed)`), the
rule mgtorch's evaluation uses (episode i of an evaluation is scene `EVAL_SCENE_SEED + i`); without a seed each
reset draws a fresh scene. Batched envs give each worker its own seed through torchrl's `seed_generator`.
"""

from __future__ import annotations

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Binary, Bounded, Composite, Unbounded
from torchrl.envs import EnvBase

from mgtorch.envs.factory import make_env
from mgtorch.errors import ConfigError


class ManipulationTorchRLEnv(EnvBase):
    """TorchRL `EnvBase` over one task's environment (batch size ()); `self.env` is the environment it steps."""

    def __init__(self, task: str = "stack", variant: str = "D0", horizon: int | None = None,
                 obs_dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                 **env_kwargs: object) -> None:
        super().__init__(device=device, batch_size=torch.Size([]))
        self.env = make_env(task, variant, **env_kwargs)
        self.horizon = self.env.task.horizon if horizon is None else int(horizon)
        if self.horizon < 1:
            raise ConfigError(f"horizon must be >= 1 control step, got {self.horizon}")
        if not obs_dtype.is_floating_point:
            raise ConfigError(f"obs_dtype must be a floating-point torch dtype, got {obs_dtype}")
        self.obs_dtype = obs_dtype
        self._next_seed: int | None = None
        example = self.env.reset(seed=0)  # the observation's keys and shapes for this task and variant
        self._obs_keys = tuple(example)
        obs_specs = {key: self._obs_spec(value) for key, value in example.items()}
        obs_specs["success"] = Binary(n=1, dtype=torch.bool, device=self.device)
        self.observation_spec = Composite(obs_specs, device=self.device)
        self.action_spec = Bounded(-1.0, 1.0, shape=(self.env.action_dim,), dtype=torch.float32, device=self.device)
        self.reward_spec = Unbounded(shape=(1,), dtype=torch.float32, device=self.device)
        flag = Binary(n=1, dtype=torch.bool, device=self.device)
        self.done_spec = Composite(done=flag.clone(), terminated=flag.clone(), truncated=flag.clone(),
                                   device=self.device)

    def _obs_spec(self, value: np.ndarray) -> Bounded | Unbounded:
        if value.dtype == np.uint8:  # camera images
            return Bounded(0, 255, shape=value.shape, dtype=torch.uint8, device=self.device)
        return Unbounded(shape=value.shape, dtype=self.obs_dtype, device=self.device)

    def _observation(self, obs: dict[str, np.ndarray], success: bool) -> dict[str, torch.Tensor]:
        out = {}
        for key in self._obs_keys:
            value = obs[key]
            dtype = torch.uint8 if value.dtype == np.uint8 else self.obs_dtype
            out[key] = torch.as_tensor(value, dtype=dtype, device=self.device)
        out["success"] = torch.tensor([success], device=self.device)
        return out

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: object) -> TensorDictBase:
        seed = self._next_seed
        if seed is not None:
            self._next_seed = seed + 1
        obs = self.env.reset(seed=seed)
        false = torch.zeros(1, dtype=torch.bool, device=self.device)
        return TensorDict({**self._observation(obs, False), "done": false, "terminated": false.clone(),
                           "truncated": false.clone()}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict["action"].detach().to("cpu", torch.float64).numpy()
        obs, reward, success, _ = self.env.step(action)
        terminated = bool(success)
        truncated = self.env.num_steps >= self.horizon and not terminated
        dev = self.device
        return TensorDict({
            **self._observation(obs, terminated),
            "reward": torch.tensor([reward], dtype=torch.float32, device=dev),
            "done": torch.tensor([terminated or truncated], device=dev),
            "terminated": torch.tensor([terminated], device=dev),
            "truncated": torch.tensor([truncated], device=dev),
        }, batch_size=self.batch_size, device=dev)

    def _set_seed(self, seed: int | None) -> None:
        self._next_seed = None if seed is None else int(seed)

    def close(self, *, raise_if_closed: bool = True) -> None:
        close = getattr(self.env, "close", None)  # releases a camera renderer where the env has one
        if close is not None:
            close()
        super().close(raise_if_closed=raise_if_closed)


def make_torchrl_env(task: str = "stack", variant: str = "D0", **env_kwargs: object) -> ManipulationTorchRLEnv:
    """The TorchRL environment of a registered task and variant. ``env_kwargs``: ``horizon``, ``obs_dtype``,
    ``device``, and any `EnvConfig` field (``perturb="dynamic"``, ``cameras=(...)``, ...)."""
    return ManipulationTorchRLEnv(task, variant, **env_kwargs)
