"""Where and how training computes: the device (``auto | cpu | cuda``), CPU threads, and the precision
(``fp32``, ``bf16`` autocast, or ``auto``: bf16 where the device multiplies bfloat16 natively).

The config keeps what was asked (``auto`` included: a resumed run is compared on that, so the same command
resumes on another machine); :func:`resolve_device` and :func:`resolve_precision` give what runs there, which
the summary records.
"""

from __future__ import annotations

import torch

from mgtorch.errors import ConfigError

PRECISIONS = ("auto", "fp32", "bf16")
DEVICES = ("auto", "cpu", "cuda")


def native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AMX tiles or AVX512-BF16), so autocast pays off."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_device(device: str) -> torch.device:
    """``auto`` -> CUDA where torch sees a GPU, else the CPU; ``cuda`` without one is a ConfigError."""
    if device not in DEVICES:
        raise ConfigError(f"device must be one of {list(DEVICES)}, got {device!r}")
    if device == "cuda" and not torch.cuda.is_available():
        raise ConfigError("device=cuda but torch sees no CUDA GPU here (torch.cuda.is_available() is false); "
                          "pass device=cpu or device=auto")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    return torch.device(device)


def resolve_precision(precision: str, device: torch.device | str = "cpu") -> str:
    """``auto`` -> ``bf16`` where ``device`` has native bfloat16 (CPU: :func:`native_bf16`; CUDA: torch's
    ``is_bf16_supported``), else ``fp32``; an explicit choice is kept."""
    if precision != "auto":
        return precision
    if torch.device(device).type == "cuda":
        return "bf16" if torch.cuda.is_bf16_supported() else "fp32"
    return "bf16" if native_bf16() else "fp32"


def apply_threads(threads: int) -> int:
    """Set torch's intra-op CPU threads (0: leave torch's default, one per core) and return the count in use."""
    if threads < 0:
        raise ConfigError(f"threads must be an integer >= 0 (0: torch's default), got {threads!r}")
    if threads:
        torch.set_num_threads(threads)
    return torch.get_num_threads()


def autocast(precision: str, device_type: str = "cpu") -> torch.autocast:
    """The context a forward pass runs in: bfloat16 autocast on ``device_type`` for ``bf16``, a no-op otherwise."""
    return torch.autocast(device_type, dtype=torch.bfloat16, enabled=precision == "bf16")
