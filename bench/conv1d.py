"""Native ``nn.Conv1d`` against ``models.unet1d.GemmConv1d``'s im2col product, per U-Net layer shape.

    .venv/bin/python bench/conv1d.py [--threads 1] [--repeats 5]

The shapes are the kernel-5 "same" convolutions of Diffusion Policy's published low-dim U-Net (down_dims
(256, 512, 1024), horizon 16: sequence lengths 16, 8 and 4) and the compact preset (64, 128). Training: forward +
backward at batch 256, fp32 and under bf16 autocast (as ``train.py precision=bf16``). Inference: forward at
batch 1 without gradients, fp32. Both paths run in the same process, interleaved, so each row's ratio is
measured under the same load; ``GemmConv1d`` takes the product path when training layers of at least
``GEMM_MIN_CHANNELS`` input channels.
"""

from __future__ import annotations

import argparse

import torch
from timing import timed, train_step
from torch import nn

from models.unet1d import GEMM_MIN_CHANNELS, GemmConv1d

SHAPES = [  # (in channels, out channels, sequence length)
    (64, 64, 16), (128, 128, 8), (256, 256, 16), (512, 512, 8), (1024, 512, 8),
    (512, 1024, 4), (1024, 1024, 4), (2048, 512, 4), (512, 512, 4),
]


def infer(forward, x: torch.Tensor):
    def run() -> None:
        with torch.no_grad():
            forward(x)
    return run


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--shapes", type=int, default=0, help="only the first N shapes (0: all)")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    print(f"threads={args.threads}  GEMM_MIN_CHANNELS={GEMM_MIN_CHANNELS}  (ms, median of {args.repeats}; "
          f"ratio = native / gemm, > 1: the product is faster)")
    print("| C_in -> C_out, T | train fp32 native / gemm | ratio | train bf16 native / gemm | ratio "
          "| infer B=1 native / gemm | ratio |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for c_in, c_out, length in SHAPES[: args.shapes or None]:
        native = nn.Conv1d(c_in, c_out, 5, padding=2)
        gemm = GemmConv1d(c_in, c_out, 5, padding=2)
        gemm.load_state_dict(native.state_dict())
        x = torch.randn(256, c_in, length, requires_grad=True)
        x1 = torch.randn(1, c_in, length)
        cells = []
        for kind in ("fp32", "bf16", "infer"):
            t_native, t_gemm = (
                1000 * timed(infer(f, x1) if kind == "infer" else train_step(f, x, kind == "bf16"), args.repeats, 1)
                for f in (native, gemm.gemm_forward)
            )
            cells += [f"{t_native:.2f} / {t_gemm:.2f}", f"{t_native / t_gemm:.2f}x"]
        print(f"| {c_in} -> {c_out}, {length} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
