"""What the render stage runs on, and the choices made from it: precision and the split of the cores.

Pure functions (``native_bf16``, ``resolve_autocast``, ``choose_layout``) take a description of
the machine, so the choices can be tested for any machine; ``this_machine()`` describes the one
this process runs on. The rules are documented in docs/render.md ("Precision and cores").
"""

from __future__ import annotations

import math
import os
import platform
from dataclasses import dataclass

#: CPU flags (``/proc/cpuinfo``: x86 ``flags``, Arm ``Features``) that give native bf16 matrix maths.
BF16_FLAGS = frozenset({"avx512_bf16", "amx_bf16", "bf16"})

#: Reference per-pose core-times (one core, one thread; five 224 px views, ViT-B-32), measured on
#: the 2-core CI kind of machine (issue 12): the stage costs that ``--workers auto`` uses.
REFERENCE_RENDER_S = 0.045
REFERENCE_ENCODE_S = {"none": 5 / 16, "bf16-native": 5 / 52, "emulated": 5 / 0.8}

#: Render workers above what the render stage's share of the cores needs (``choose_layout``).
RENDER_MARGIN = 1.25


@dataclass(frozen=True)
class Machine:
    """A machine as the render stage sees it."""

    cores: int
    """CPU cores this process may use"""
    cpu_model: str
    cpu_flags: frozenset[str]
    gpu: str | None
    """name of the first CUDA device, or None"""

    @property
    def native_bf16(self) -> bool:
        """Whether the CPU does bf16 matrix maths natively (see ``native_bf16``)."""
        return native_bf16(self.cpu_flags)

    def describe(self) -> str:
        """One line: CPU model, cores, native bf16, GPU."""
        return (f"{self.cpu_model}; {self.cores} cores; native bf16: {'yes' if self.native_bf16 else 'no'}; "
                f"GPU: {self.gpu or 'none'}")


@dataclass(frozen=True)
class Layout:
    """How the local backend splits the machine."""

    render_workers: int
    """render processes, one thread each"""
    encoder_threads: int
    """CPU: encoder threads of one torch thread each, encoding chunks side by side; CUDA: 1 feeding thread"""


def native_bf16(cpu_flags: frozenset[str] | set[str]) -> bool:
    """True when the CPU flags include AVX512-BF16, AMX-BF16 (x86) or BF16 (Arm).

    torch 2.14 reports only the vector width (``torch.backends.cpu.get_cpu_capability()``:
    'AVX2', 'AVX512', ...), which does not tell whether bf16 is native, so the flags decide.
    Without them torch computes bf16 matrix products in a slow generic path (measured: about
    15x slower than fp32 on an AVX2 CPU).
    """
    return bool(BF16_FLAGS & set(cpu_flags))


def resolve_autocast(requested: str, device: str, cpu_has_native_bf16: bool) -> str:
    """The autocast dtype to use: ``auto`` is fp16 on CUDA, bf16 on a CPU with native bf16, else none (fp32).

    Any other value is returned as it is (an explicit choice always wins).
    """
    if requested != "auto":
        return requested
    if device.split(":")[0] == "cuda":
        return "fp16"
    return "bf16" if cpu_has_native_bf16 else "none"


def reference_encode_s(autocast: str, cpu_has_native_bf16: bool) -> float:
    """Reference per-pose encode core-time on CPU for a resolved autocast dtype."""
    if autocast == "none":
        return REFERENCE_ENCODE_S["none"]
    if autocast == "bf16" and cpu_has_native_bf16:
        return REFERENCE_ENCODE_S["bf16-native"]
    return REFERENCE_ENCODE_S["emulated"]


def choose_layout(cores: int, render_s: float, encode_s: float, cuda: bool) -> Layout:
    """Render workers and encoder threads for a machine and the per-pose core-times of the two stages.

    CUDA: every core but one renders (the GPU encodes; the remaining core stages batches for
    it and writes shards); one thread feeds the GPU. CPU: as many encoder threads as cores (so
    the encoders alone can fill the machine while the renderers wait for room) and enough
    render workers ``k`` that, with all ``k + cores`` threads runnable and the cores shared
    evenly among them, the workers still get the render stage's share ``r = render_s /
    (render_s + encode_s)`` of the machine, with a margin: ``k = ceil(RENDER_MARGIN * cores * r /
    (1 - r))``, between 1 and ``cores``. Render workers that are ahead block, costing nothing.
    """
    if cores < 1 or render_s <= 0 or encode_s < 0:
        raise ValueError(f"need cores >= 1 and positive stage costs, got {cores}, {render_s}, {encode_s}")
    if cuda:
        return Layout(max(1, cores - 1), 1)
    if encode_s == 0:
        return Layout(cores, cores)
    r = render_s / (render_s + encode_s)
    return Layout(min(cores, max(1, math.ceil(RENDER_MARGIN * cores * r / (1 - r)))), cores)


def this_machine() -> Machine:
    """This machine: usable cores (affinity), CPU model and flags (/proc/cpuinfo), first CUDA device."""
    import torch

    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    fields: dict[str, str] = {}
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                key, _, value = line.partition(":")
                fields.setdefault(key.strip(), value.strip())
    except OSError:
        pass
    model = fields.get("model name") or fields.get("Model") or platform.processor() or platform.machine()
    flags = frozenset((fields.get("flags") or fields.get("Features") or "").split())
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else None
    return Machine(cores, model, flags, gpu)
