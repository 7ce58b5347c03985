"""Peer: robomimic 0.3.0 BC-RNN-GMM training iterations per second (run in bench/.venv-robomimic).

    bench/.venv-robomimic/bin/python bench/peers/robomimic_bc_rnn.py --obs-dim 23 --action-dim 7 --seconds 20

robomimic's own config factory and algorithm (`algo_factory("bc", ...)` with rnn and gmm enabled: LSTM 2 x 400,
sequence 10, GMM 5 modes, Adam 1e-3), trained with `train_on_batch` on batches of the shapes bench/train.py
uses for mgtorch (random values: the speed of a step does not depend on them). Prints one JSON line.

    bench/.venv-robomimic/bin/python bench/peers/robomimic_bc_rnn.py --data FILE.hdf5 --seconds 20

With ``--data``: robomimic's whole training loop instead, as its ``train.py`` runs it: ``SequenceDataset`` on the
file through ``TrainUtils.load_data_for_training`` with robomimic's config defaults (``hdf5_cache_mode="all"``,
``hdf5_load_next_obs``, the low-dim keys eef pos, eef quat, gripper qpos, object), a ``DataLoader`` with its
``num_data_workers`` (0), and ``TrainUtils.run_epoch``, which loads, processes and trains on each batch. The
dataset load at start-up is not timed. The JSON line then also holds run_epoch's per-step timing split.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import OrderedDict

import torch


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--obs-dim", type=int, default=0, help="random-batch mode: flat observation size")
    p.add_argument("--action-dim", type=int, default=7)
    p.add_argument("--batch-size", type=int, default=100)
    p.add_argument("--seq-len", type=int, default=10)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: leave torch's default)")
    p.add_argument("--data", default="", help="a robomimic hdf5: time robomimic's whole loop on it (see above)")
    args = p.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    import robomimic.utils.obs_utils as obs_utils
    from robomimic.algo import algo_factory
    from robomimic.config import config_factory

    config = config_factory("bc")
    with config.values_unlocked():
        config.algo.rnn.enabled = True
        config.algo.rnn.horizon = args.seq_len
        config.algo.rnn.hidden_dim = 400
        config.algo.rnn.num_layers = 2
        config.algo.gmm.enabled = True
        config.algo.gmm.num_modes = 5
        config.algo.actor_layer_dims = ()
        config.algo.optim_params.policy.learning_rate.initial = 1e-3
        config.train.seq_length = args.seq_len
        config.train.batch_size = args.batch_size
        config.observation.modalities.obs.low_dim = ["flat"] if not args.data else list(LOW_DIM_KEYS)
        if args.data:
            config.train.data = args.data
    obs_utils.initialize_obs_utils_with_config(config)
    if args.data:
        return full_loop(config, args)
    algo = algo_factory("bc", config, obs_key_shapes=OrderedDict(flat=[args.obs_dim]), ac_dim=args.action_dim,
                        device=torch.device("cpu"))
    B, T = args.batch_size, args.seq_len

    def batch() -> dict:
        return {"obs": {"flat": torch.randn(B, T, args.obs_dim)}, "actions": torch.rand(B, T, args.action_dim) * 2 - 1,
                "goal_obs": None}

    for _ in range(3):  # warm-up
        algo.train_on_batch(algo.process_batch_for_training(batch()), epoch=0, validate=False)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < args.seconds:
        algo.train_on_batch(algo.process_batch_for_training(batch()), epoch=0, validate=False)
        n += 1
    elapsed = time.perf_counter() - t0
    params = sum(q.numel() for q in algo.nets.parameters())
    print(json.dumps({"peer": "robomimic 0.3.0 BC-RNN-GMM", "iters_per_s": n / elapsed, "iters": n,
                      "batch_size": B, "seq_len": T, "params": params, "threads": torch.get_num_threads()}))


LOW_DIM_KEYS = ("robot0_eef_pos", "robot0_eef_quat", "robot0_gripper_qpos", "object")


def full_loop(config, args: argparse.Namespace) -> None:  # noqa: ANN001 (a robomimic Config)
    import robomimic.utils.file_utils as file_utils
    import robomimic.utils.train_utils as train_utils
    from robomimic.algo import algo_factory
    from torch.utils.data import DataLoader

    shape_meta = file_utils.get_shape_metadata_from_dataset(dataset_path=args.data, all_obs_keys=list(LOW_DIM_KEYS))
    trainset, _ = train_utils.load_data_for_training(config, obs_keys=shape_meta["all_obs_keys"])
    loader = DataLoader(trainset, batch_size=config.train.batch_size, shuffle=True,
                        num_workers=config.train.num_data_workers, drop_last=True)
    algo = algo_factory("bc", config, obs_key_shapes=shape_meta["all_shapes"], ac_dim=shape_meta["ac_dim"],
                        device=torch.device("cpu"))
    train_utils.run_epoch(algo, loader, epoch=1, num_steps=3)  # warm-up
    n, t0, timing = 0, time.perf_counter(), {}
    while time.perf_counter() - t0 < args.seconds:
        log = train_utils.run_epoch(algo, loader, epoch=1, num_steps=10)
        n += 10
        for k, v in log.items():
            if k.startswith("Time_"):
                timing[k] = timing.get(k, 0.0) + v * 60  # run_epoch reports minutes per epoch of 10 steps
    elapsed = time.perf_counter() - t0
    print(json.dumps({"peer": "robomimic 0.3.0 BC-RNN-GMM, run_epoch on the file", "iters_per_s": n / elapsed,
                      "iters": n, "batch_size": config.train.batch_size, "seq_len": config.train.seq_length,
                      "ms_per_iter": {k: 1000 * v / n for k, v in timing.items()},
                      "threads": torch.get_num_threads()}))


if __name__ == "__main__":
    main()
