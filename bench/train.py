"""Training and inference speed of every registered policy on the same data, beside the peers.

    .venv/bin/python bench/train.py [--data FILE] [--seconds 20] [--threads 1] [--peers]

Data: a generated robomimic HDF5 (default: the Stack D0 demos `python generate.py` writes); windows are drawn by
mgtorch's own SequenceDataset/DataLoader, so the figure includes batching. Per policy, at the published
settings (bc_rnn: batch 100, sequence 10; diffusion: batch 256, horizon 16, the published U-Net (256, 512, 1024)
and the compact preset): optimiser steps per second and samples per second (steps x batch), then inference time
per action chunk (bc/bc_rnn: one action; diffusion: one DDIM denoising of a chunk of n_action_steps actions),
batch 1, two ways: "ms/chunk", the median of repeated first calls of an episode on real observations (the
peer's protocol, so the two compare); "loop ms", the median over 40 chunks computed in a real rollout of the
data's own environment, MuJoCo stepping the scene between calls as in evaluation (so caches hold what they would
in use). The "(bf16)" rows train as `train.py precision=bf16` does (autocast to bfloat16; inference stays fp32);
the peers run fp32, their default. train.py's default, precision=auto, is bf16 on CPUs with native bfloat16
(AMX / AVX512-BF16) and fp32 elsewhere: the ratio lines name which one the default is on this host.
--peers also runs, in the same run with the same shapes and thread count, robomimic 0.3.0's BC-RNN-GMM
(bench/peers/robomimic_bc_rnn.py in bench/.venv-robomimic) and lerobot 0.4.4's DiffusionPolicy at the published
size (bench/peers/lerobot_diffusion.py in bench/.venv-lerobot); `bash bench/setup_peers.sh` makes both venvs.
robomimic runs twice: train_on_batch on random batches (the kernel-for-kernel comparison), and its whole
run_epoch loop on --data with its own SequenceDataset and DataLoader (loading included, as on our side).
It prints the ratios. The host is a shared 2-core VM: run it with nothing else going.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import time
from pathlib import Path

import h5py
import torch
from torch.utils.data import DataLoader

from mgtorch.envs.base import ManipulationEnv
from mgtorch.training.actions import step_env
from mgtorch.training.dataset import SequenceDataset, obs_vector
from mgtorch.training.precision import autocast, resolve_precision
from models.base import PolicyBase
from models.diffusion import COMPACT
from models.optim import make_optimizer
from models.registry import make_config, make_policy

REPO = Path(__file__).resolve().parents[1]
SETTINGS = {  # name -> (policy, overrides, batch size[, precision])
    "bc": ("bc", {}, 100),
    "bc_rnn": ("bc_rnn", {}, 100),
    "bc_rnn (bf16)": ("bc_rnn", {}, 100, "bf16"),
    "diffusion (published U-Net)": ("diffusion", {}, 256),
    "diffusion (published, bf16)": ("diffusion", {}, 256, "bf16"),
    "diffusion (compact)": ("diffusion", COMPACT, 256),
    "diffusion (3 levels, 8 DDIM)": ("diffusion", {"down_dims": (64, 128, 256), "diffusion_step_embed_dim": 64,
                                                   "num_inference_steps": 8}, 256),
}


def train_speed(name: str, overrides: dict, batch_size: int, data: Path, seconds: float,
                precision: str = "fp32", loop_chunks: int = 40) -> dict:
    cfg = make_config(name, overrides)
    ds = SequenceDataset(data, seq_len=cfg.seq_len, pad_before=cfg.pad_before, pad_after=cfg.pad_after)
    policy = make_policy(name, cfg, ds.obs_dim, ds.action_dim)
    policy.fit_normalizers(*ds.all_steps())
    policy.train()
    opt = make_optimizer(policy)
    loader = DataLoader(ds, batch_size=batch_size, shuffle=True, drop_last=True,
                        generator=torch.Generator().manual_seed(0))

    def step(batch: dict) -> None:
        with autocast(precision):  # as train.py precision=
            loss = policy.compute_loss(batch)["loss"].float()
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        policy.after_optimizer_step()

    it = iter(loader)
    for _ in range(2):  # warm-up
        step(next(it))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        try:
            batch = next(it)
        except StopIteration:
            it = iter(loader)
            batch = next(it)
        step(batch)
        n += 1
    elapsed = time.perf_counter() - t0
    policy.eval()
    obs = ds.obs[0]
    with torch.no_grad():  # warm-up of the inference path
        policy.reset()
        policy.act(torch.from_numpy(obs[0])[None])
    chunk = getattr(cfg, "n_action_steps", 1)
    times = []
    for rep in range(15 if name == "diffusion" else 50):
        policy.reset()
        with torch.no_grad():
            x = torch.from_numpy(obs[rep % len(obs)])[None]
            t = time.perf_counter()
            policy.act(x)  # first call of an episode: a new chunk (diffusion) / one LSTM step (bc_rnn)
            times.append(time.perf_counter() - t)
    params = sum(p.numel() for p in policy.parameters() if p.requires_grad)
    return {"steps_per_s": n / elapsed, "samples_per_s": n * batch_size / elapsed, "batch_size": batch_size,
            "chunk": chunk, "ms_per_chunk": 1000 * statistics.median(times), "params": params,
            "loop_ms_per_chunk": 1000 * closed_loop_chunk_time(policy, data, ds.obs_keys, chunk, chunks=loop_chunks),
            **({"loop_ms_eager": 1000 * closed_loop_chunk_time(policy, data, ds.obs_keys, chunk, loop_chunks,
                                                               traced=False)} if name == "diffusion" else {}),
            "obs_dim": ds.obs_dim, "action_dim": ds.action_dim}


def closed_loop_chunk_time(policy: PolicyBase, data: Path, obs_keys: tuple[str, ...], chunk: int,
                           chunks: int, traced: bool = True) -> float:
    """Median seconds of the ``policy.act`` calls that compute a new chunk, in a real rollout (batch 1) of the
    environment ``data`` was generated in: MuJoCo steps the scene between calls, as in evaluation. A chunked
    policy computes one on the first call of an episode and every ``chunk`` calls after it (its action queue).
    traced=False: diffusion denoises with the eager module instead of its TorchScript trace (the default)."""
    if hasattr(policy, "trace_inference"):
        policy.trace_inference = traced
    with h5py.File(data, "r") as f:
        kwargs = json.loads(f["data"].attrs["env_args"])["env_kwargs"]
    env = ManipulationEnv(task=kwargs["task"], variant=kwargs["variant"])
    times: list[float] = []
    obs, calls, seed = env.reset(seed=0), 0, 0
    policy.reset()
    with torch.no_grad():
        while len(times) < chunks:
            x = torch.from_numpy(obs_vector(obs, obs_keys))[None]
            t = time.perf_counter()
            action = policy.act(x)
            if calls % chunk == 0:
                times.append(time.perf_counter() - t)
            calls += 1
            obs, _, done, info = step_env(env, action[0].numpy(), policy.cfg.action_space)
            if done or info.get("success"):
                seed += 1
                obs, calls = env.reset(seed=seed), 0
                policy.reset()
    if hasattr(policy, "trace_inference"):
        policy.trace_inference = True
    return statistics.median(times)


def robomimic_peer(obs_dim: int, action_dim: int, seconds: float, threads: int, data: Path | None = None
                   ) -> dict | None:
    """robomimic's train_on_batch on random batches; with ``data``, its whole run_epoch loop on that file."""
    py = REPO / "bench" / ".venv-robomimic" / "bin" / "python"
    if not py.exists():
        print("robomimic peer: bench/.venv-robomimic missing (bash bench/setup_peers.sh robomimic); skipped")
        return None
    inputs = ["--data", str(data)] if data else ["--obs-dim", str(obs_dim), "--action-dim", str(action_dim)]
    proc = subprocess.run([str(py), str(REPO / "bench" / "peers" / "robomimic_bc_rnn.py"), *inputs,
                           "--seconds", str(seconds), "--threads", str(threads)], capture_output=True, text=True,
                          cwd=REPO)
    if proc.returncode != 0:
        print(f"robomimic peer failed:\n{proc.stderr[-2000:]}")
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def lerobot_peer(obs_dim: int, action_dim: int, seconds: float, threads: int) -> dict | None:
    py = REPO / "bench" / ".venv-lerobot" / "bin" / "python"
    if not py.exists():
        print("lerobot peer: bench/.venv-lerobot missing (bash bench/setup_peers.sh lerobot); skipped")
        return None
    state_dim = 9  # robot0_eef_pos (3), robot0_eef_quat (4), robot0_gripper_qpos (2): the rest is the objects'
    proc = subprocess.run([str(py), str(REPO / "bench" / "peers" / "lerobot_diffusion.py"), "--state-dim",
                           str(state_dim), "--env-dim", str(obs_dim - state_dim), "--action-dim", str(action_dim),
                           "--seconds", str(seconds), "--threads", str(threads)], capture_output=True, text=True,
                          cwd=REPO)
    if proc.returncode != 0:
        print(f"lerobot peer failed:\n{proc.stderr[-2000:]}")
        return None
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", default="data/generated/stack_D0_transform/demo.hdf5")
    p.add_argument("--seconds", type=float, default=20.0, help="training time measured per policy")
    p.add_argument("--threads", type=int, default=1, help="torch threads for every side")
    p.add_argument("--only", nargs="*", default=None, help=f"subset of {list(SETTINGS)}")
    p.add_argument("--peers", action="store_true", help="also run the robomimic and lerobot peers in their venvs")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    data = Path(args.data)
    if not data.exists():
        sys.exit(f"bench/train.py: {data} not found; make it with `python generate.py` or pass --data")
    print(f"bench/train.py: data {data}, {args.seconds:.0f} s per policy, torch {torch.__version__}, "
          f"{args.threads} thread(s)")
    print(f"{'policy':<30} {'params':>10} {'batch':>5} {'steps/s':>8} {'samples/s':>10} {'ms/chunk':>9} "
          f"{'loop ms':>8} {'chunk':>5}")
    rows = {}
    for label in args.only or SETTINGS:
        name, overrides, bs, *precision = SETTINGS[label]
        r = rows[label] = train_speed(name, overrides, bs, data, args.seconds, *precision)
        print(f"{label:<30} {r['params']:>10,} {bs:>5} {r['steps_per_s']:>8.2f} {r['samples_per_s']:>10.0f} "
              f"{r['ms_per_chunk']:>9.2f} {r['loop_ms_per_chunk']:>8.2f} {r['chunk']:>5}", flush=True)
    for label, r in rows.items():
        if "loop_ms_eager" in r:
            print(f"{label}: ms per chunk in closed loop {r['loop_ms_per_chunk']:.2f} traced, {r['loop_ms_eager']:.2f} "
                  f"eager ({r['loop_ms_eager'] / r['loop_ms_per_chunk']:.2f}x)" +
                  (f"; goal < 10 with {args.threads} thread(s)" if label == "diffusion (compact)" else ""))
    if args.peers and "bc_rnn" in rows:
        peer = robomimic_peer(rows["bc_rnn"]["obs_dim"], rows["bc_rnn"]["action_dim"], args.seconds, args.threads)
        if peer is not None:
            ratio = rows["bc_rnn"]["steps_per_s"] / peer["iters_per_s"]
            print(f"{peer['peer']:<30} {peer['params']:>10,} {peer['batch_size']:>5} {peer['iters_per_s']:>8.2f} "
                  f"{peer['iters_per_s'] * peer['batch_size']:>10.0f}")
            print(f"ratio bc_rnn mgtorch / robomimic iterations/s: fp32 {ratio:.2f}x" + (
                f", bf16 {rows['bc_rnn (bf16)']['steps_per_s'] / peer['iters_per_s']:.2f}x" if "bc_rnn (bf16)" in rows
                else "") + f" (goal >= 1.5x; train.py's default here: {resolve_precision('auto')})")
        loop = robomimic_peer(0, 0, args.seconds, args.threads, data=data)
        if loop is not None:  # robomimic's own loop on the same file, loading included (as ours is above)
            split = ", ".join(f"{k[5:]} {v:.1f}" for k, v in loop["ms_per_iter"].items() if k != "Time_Epoch")
            print(f"{'robomimic run_epoch on --data':<30} {'':>10} {loop['batch_size']:>5} {loop['iters_per_s']:>8.2f} "
                  f"{loop['iters_per_s'] * loop['batch_size']:>10.0f}   (ms per iteration: {split})")
            print(f"ratio bc_rnn mgtorch / robomimic run_epoch: fp32 "
                  f"{rows['bc_rnn']['steps_per_s'] / loop['iters_per_s']:.2f}x")
    published = "diffusion (published U-Net)"
    if args.peers and published in rows:
        ours = rows[published]
        peer = lerobot_peer(ours["obs_dim"], ours["action_dim"], args.seconds, args.threads)
        if peer is not None:
            print(f"{peer['peer']:<30} {peer['params']:>10,} {peer['batch_size']:>5} {peer['steps_per_s']:>8.2f} "
                  f"{peer['steps_per_s'] * peer['batch_size']:>10.0f} {peer['ms_per_chunk']:>9.2f} {'':>8} {8:>5}")
            bf16 = rows.get("diffusion (published, bf16)")
            print(f"ratio diffusion (published) mgtorch / lerobot steps/s: fp32 "
                  f"{ours['steps_per_s'] / peer['steps_per_s']:.2f}x" +
                  (f", bf16 {bf16['steps_per_s'] / peer['steps_per_s']:.2f}x" if bf16 else "") +
                  f" (goal >= 1x); ms per chunk {ours['ms_per_chunk']:.0f} vs {peer['ms_per_chunk']:.0f}")


if __name__ == "__main__":
    main()
