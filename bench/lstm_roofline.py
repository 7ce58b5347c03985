"""How fast could BC-RNN train in fp32 on this CPU? ``nn.LSTM`` against the floor set by its own matrix products.

    .venv/bin/python bench/lstm_roofline.py [--threads 1] [--repeats 15] [--obs-dim 32]

BC-RNN-GMM's low-dim settings (robomimic): 2 x 400 LSTM, sequence 10, batch 100, 7-D actions. Nearly all of a
training step is the LSTM forward and backward (oneDNN's ``mkldnn_rnn_layer`` and its backward), the same
kernels for us and for robomimic. The question is how much faster any fp32 implementation could be.

The floor: an LSTM layer's forward and backward cannot do less than these matrix products (input size I,
hidden H, batch B, sequence T, zero initial state, so step 0 has no recurrent product):

- forward: the input gates of all steps ``[T B, I] @ [I, 4H]``; per step ``[B, H] @ [H, 4H]`` (T - 1 times);
- backward: per step ``[B, 4H] @ [4H, H]`` for dh (T - 1 times); the weight gradients
  ``[4H, T B] @ [T B, I]`` and ``[4H, (T-1) B] @ [(T-1) B, H]``; the input gradient ``[T B, 4H] @ [4H, I]``
  (layer 2 only: the observations need no gradient).

Each product is timed alone with MKL (``torch.mm``) and the times are summed: the LSTM cost if its gate
non-linearities were free and every product ran as fast as it does in isolation. The script also times
``nn.LSTM``'s forward + backward and a whole ``bc_rnn`` training step (GMM loss, backward, Adam) on random
batches of the same shapes, and prints the whole-step speed-up that the floor allows, all measured in this run.
CPU time of this thread is measured (``time.thread_time``), so other processes on the host change it less.
"""

from __future__ import annotations

import argparse

import torch
from timing import timed, train_step
from torch import nn

from models.optim import make_optimizer
from models.registry import make_policy

BATCH, SEQ, HIDDEN, LAYERS, ACTION_DIM = 100, 10, 400, 2, 7


def product_floor(obs_dim: int, repeats: int) -> list[tuple[tuple[int, int, int], int, float]]:
    """``((m, k, n), count, seconds each)`` for every matrix product of the LSTM's forward + backward."""
    B, T, H = BATCH, SEQ, HIDDEN
    shapes: dict[tuple[int, int, int], int] = {}  # (m, k, n) -> count
    for layer in range(LAYERS):
        inp = obs_dim if layer == 0 else H
        for mkn, count in (
            ((T * B, inp, 4 * H), 1),  # input gates
            ((B, H, 4 * H), T - 1),  # recurrent gates
            ((B, 4 * H, H), T - 1),  # dh
            ((4 * H, T * B, inp), 1),  # dW_ih
            ((4 * H, (T - 1) * B, H), 1),  # dW_hh
            ((T * B, 4 * H, inp), 1 if layer > 0 else 0),  # dx
        ):
            if count:
                shapes[mkn] = shapes.get(mkn, 0) + count
    rows = []
    for (m, k, n), count in shapes.items():
        a, b = torch.randn(m, k), torch.randn(k, n)
        rows.append(((m, k, n), count, timed(lambda a=a, b=b: torch.mm(a, b), repeats * 3)))
    return rows


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=15)
    p.add_argument("--obs-dim", type=int, default=32, help="Stack low-dim: eef pos 3 + quat 4 + gripper 2 + object 23")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)

    lstm = nn.LSTM(args.obs_dim, HIDDEN, LAYERS, batch_first=True)
    x = torch.randn(BATCH, SEQ, args.obs_dim)

    policy = make_policy("bc_rnn", None, args.obs_dim, ACTION_DIM)
    policy.fit_normalizers(torch.randn(1000, args.obs_dim), torch.rand(1000, ACTION_DIM) * 2 - 1)
    policy.train()
    opt = make_optimizer(policy)
    batch = {"obs": torch.randn(BATCH, SEQ, args.obs_dim), "actions": torch.rand(BATCH, SEQ, ACTION_DIM) * 2 - 1}

    def policy_step() -> None:
        loss = policy.compute_loss(batch)["loss"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()

    t_step = timed(policy_step, args.repeats)
    t_lstm = timed(train_step(lambda v: lstm(v)[0], x, bf16=False), args.repeats)
    t_lstm_bf16 = timed(train_step(lambda v: lstm(v)[0], x, bf16=True), args.repeats)
    floor_rows = product_floor(args.obs_dim, args.repeats)
    t_floor = sum(count * t for _, count, t in floor_rows)
    flops = sum(count * 2.0 * m * k * n for (m, k, n), count, _ in floor_rows)

    print(f"threads {args.threads}; CPU ms per call, median of {args.repeats}\n")
    print("| matrix product | count | ms each | GFLOP/s |")
    print("| --- | --- | --- | --- |")
    for (m, k, n), count, t in floor_rows:
        print(f"| [{m}, {k}] @ [{k}, {n}] | {count} | {1000 * t:.2f} | {2 * m * k * n / t / 1e9:.0f} |")
    print("\n| what | ms |\n| --- | --- |")
    print(f"| floor: the products above, summed ({flops / 1e9:.2f} GFLOP) | {1000 * t_floor:.1f} |")
    print(f"| nn.LSTM forward + backward, fp32 | {1000 * t_lstm:.1f} |")
    print(f"| nn.LSTM forward + backward, bf16 autocast | {1000 * t_lstm_bf16:.1f} |")
    print(f"| bc_rnn training step (LSTM, GMM loss, backward, Adam), fp32 | {1000 * t_step:.1f} |")
    rest = max(t_step - t_lstm, 0.0)
    print(f"\nLSTM share of the step: {100 * t_lstm / t_step:.0f}%.")
    print(
        f"Ceiling for any fp32 LSTM: {t_lstm / t_floor:.2f}x the LSTM, {t_step / (rest + t_floor):.2f}x the whole"
        " step (gate non-linearities free, products at their isolated speed)."
    )
    print(f"bf16 autocast runs nn.LSTM {t_lstm / t_lstm_bf16:.2f}x faster than fp32.")


if __name__ == "__main__":
    main()
