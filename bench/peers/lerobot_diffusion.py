"""Peer: lerobot 0.4.4 Diffusion Policy training steps per second and ms per action chunk (bench/.venv-lerobot).

    bench/.venv-lerobot/bin/python bench/peers/lerobot_diffusion.py --state-dim 9 --env-dim 23 --seconds 20

lerobot's own `DiffusionPolicy` at the published low-dim settings (U-Net down_dims (256, 512, 1024), horizon 16,
2 observation steps, 8 action steps, 100 train timesteps, DDIM with 10 inference steps), `observation.state`
(robot) + `observation.environment_state` (objects) inputs, AdamW 1e-4, trained on random batches of the same
shapes bench/train.py uses for mgtorch (a step's cost does not depend on the values). Inference: the first
`select_action` of an episode, which denoises a whole chunk. Prints one JSON line.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

import torch

os.environ.setdefault("HF_HUB_OFFLINE", "1")


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--state-dim", type=int, required=True)
    p.add_argument("--env-dim", type=int, required=True)
    p.add_argument("--action-dim", type=int, default=7)
    p.add_argument("--batch-size", type=int, default=256)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--threads", type=int, default=0)
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    from lerobot.configs.types import FeatureType, PolicyFeature
    from lerobot.policies.diffusion.configuration_diffusion import DiffusionConfig
    from lerobot.policies.diffusion.modeling_diffusion import DiffusionPolicy

    cfg = DiffusionConfig(
        input_features={"observation.state": PolicyFeature(FeatureType.STATE, (args.state_dim,)),
                        "observation.environment_state": PolicyFeature(FeatureType.ENV, (args.env_dim,))},
        output_features={"action": PolicyFeature(FeatureType.ACTION, (args.action_dim,))},
        down_dims=(256, 512, 1024), horizon=16, n_obs_steps=2, n_action_steps=8, num_train_timesteps=100,
        noise_scheduler_type="DDIM", num_inference_steps=10, device="cpu")
    policy = DiffusionPolicy(cfg)
    policy.train()
    opt = torch.optim.AdamW(policy.parameters(), lr=1e-4, betas=(0.95, 0.999), weight_decay=1e-6)
    B = args.batch_size

    def batch() -> dict:
        return {"observation.state": torch.randn(B, 2, args.state_dim),
                "observation.environment_state": torch.randn(B, 2, args.env_dim),
                "action": torch.rand(B, 16, args.action_dim) * 2 - 1,
                "action_is_pad": torch.zeros(B, 16, dtype=torch.bool)}

    def step() -> None:
        loss, _ = policy.forward(batch())
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    step()  # warm-up
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        step()
        n += 1
    elapsed = time.perf_counter() - t0
    policy.eval()
    times = []
    with torch.no_grad():
        for _ in range(5):
            policy.reset()
            obs = {"observation.state": torch.randn(1, args.state_dim),
                   "observation.environment_state": torch.randn(1, args.env_dim)}
            t = time.perf_counter()
            policy.select_action(obs)
            times.append(time.perf_counter() - t)
    params = sum(q.numel() for q in policy.parameters() if q.requires_grad)
    print(json.dumps({"peer": "lerobot 0.4.4 DiffusionPolicy", "steps_per_s": n / elapsed, "steps": n,
                      "batch_size": B, "params": params, "ms_per_chunk": 1000 * statistics.median(times),
                      "threads": torch.get_num_threads()}))


if __name__ == "__main__":
    main()
