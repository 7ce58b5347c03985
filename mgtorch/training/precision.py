"""Training precision: ``fp32``, ``bf16`` (autocast), or ``auto`` (bf16 where the CPU multiplies bfloat16 natively)."""

from __future__ import annotations

import torch

PRECISIONS = ("auto", "fp32", "bf16")


def native_bf16() -> bool:
    """Whether this CPU multiplies bfloat16 in hardware (AMX tiles or AVX512-BF16), so autocast pays off."""
    probes = ("_is_amx_tile_supported", "_is_avx512_bf16_supported")
    return any(getattr(torch.cpu, name, lambda: False)() for name in probes)


def resolve_precision(precision: str) -> str:
    """``auto`` -> ``bf16`` on CPUs with native bfloat16 (:func:`native_bf16`), else ``fp32``."""
    if precision != "auto":
        return precision
    return "bf16" if native_bf16() else "fp32"


def autocast(precision: str) -> torch.autocast:
    """The context a training forward pass runs in: bfloat16 autocast for ``bf16``, a no-op otherwise."""
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")
