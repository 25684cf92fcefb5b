"""What this CPU does with the numerics nsrl can ask for: its model name, and whether bf16 matmuls
requested through oneDNN really run in bfloat16.

torch's ``torch.backends.mkldnn.matmul.fp32_precision = "bf16"`` (and the older
``torch.set_float32_matmul_precision("medium")``) only *allows* oneDNN to round fp32 inputs to
bfloat16 (its ``fpmath_mode``). oneDNN implements that down-conversion in its AMX kernels only; on
a CPU with AVX512-BF16 but no AMX (AMD Zen 4, Intel Cooper Lake) and on plain AVX2 it multiplies
in fp32 and the request is silently a no-op. So nsrl does not read CPU flags to decide: it asks
the ops themselves (:func:`bf16_matmuls_run`), and takes bf16 by default only where it was also
measured to pay (:func:`bf16_pays`; ``docs/performance.md``).
"""

from __future__ import annotations

import functools
import platform
from pathlib import Path
from typing import Any

import torch

_MKLDNN = torch.backends.mkldnn.matmul


@functools.cache
def cpu_model() -> str:
    """The CPU's model name (``/proc/cpuinfo``), else what :mod:`platform` knows."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def has_amx() -> bool:
    """Whether torch reports AMX tiles on this CPU."""
    return bool(getattr(torch.cpu, "_is_amx_tile_supported", lambda: False)())


def _probe_ops(g: torch.Generator) -> list[tuple[Any, tuple[torch.Tensor, ...]]]:
    """The matmul kinds and layouts the fused SAC update issues (``sac_fused.MLPPass``), at sizes
    above torch's oneDNN threshold: ``addmm`` with a transposed weight, ``mm`` with either
    operand transposed, ``baddbmm`` and ``bmm`` with a transposed operand."""
    def r(*shape: int) -> torch.Tensor:
        return torch.randn(*shape, generator=g)

    x, w, gr = r(32, 64), r(48, 64), r(32, 48)
    xe, we, ge = r(2, 32, 64), r(2, 64, 48), r(2, 32, 48)
    return [
        (torch.addmm, (r(48), x, w.t())),
        (torch.mm, (gr.t(), x)),
        (torch.mm, (gr, w)),
        (torch.baddbmm, (r(2, 1, 48), xe, we)),
        (torch.bmm, (xe.transpose(1, 2), ge)),
        (torch.bmm, (ge, we.transpose(1, 2))),
    ]


@functools.cache
def bf16_matmuls_run() -> bool:
    """Whether the matmuls the fused update issues come out different with oneDNN's
    ``fp32_precision = "bf16"`` than in fp32, i.e. bfloat16 really ran in them (any of them:
    that is the path whose speed was measured). Probed once per process; the caller's precision
    setting is restored."""
    if not torch.backends.mkldnn.is_available():
        return False
    ops = _probe_ops(torch.Generator().manual_seed(0))
    before = _MKLDNN.fp32_precision
    try:
        _MKLDNN.fp32_precision = "ieee"
        exact = [op(*args) for op, args in ops]
        _MKLDNN.fp32_precision = "bf16"
        low = [op(*args) for op, args in ops]
    finally:
        _MKLDNN.fp32_precision = before
    return any(not torch.equal(a, b) for a, b in zip(exact, low, strict=True))


def bf16_pays() -> bool:
    """Whether ``sac.matmul = "auto"`` takes bf16: it really runs (:func:`bf16_matmuls_run`) and
    the CPU has AMX, the one kind on which bf16 hidden matmuls were measured to speed up a run."""
    return has_amx() and bf16_matmuls_run()


def numerics() -> dict[str, Any]:
    """What a run's provenance records of the CPU's numerics."""
    return {"cpu": cpu_model(), "amx": has_amx(), "bf16_matmuls_run": bf16_matmuls_run()}


def available_memory() -> int | None:
    """Bytes of memory available to a new allocation (Linux's ``MemAvailable``; ``None`` elsewhere)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None
    return None
