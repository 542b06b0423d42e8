"""open_clip's standard image transform on whole batches on the device, equal bit for bit to the transform.

open_clip's transform for CLIP models is Resize(shortest side, bicubic) -> CenterCrop -> RGB ->
ToTensor -> Normalize, image by image through PIL. :func:`standard_transform` recognises it;
:func:`pil_bicubic_resize` is PIL's 8-bit bicubic resampling (``Image.resize(..., BICUBIC)``,
Pillow's ``Resample.c``: separable, horizontal pass first, 22-bit fixed-point coefficients,
each pass rounded and clipped to uint8) as the same int32 arithmetic on a torch batch, so square images
of any size are resized on the device to exactly the pixels PIL gives, then scaled and
normalised as ToTensor and Normalize do.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

#: Pillow's fixed-point precision of 8-bit resampling coefficients (``32 - 8 - 2``).
PRECISION_BITS = 22


@dataclass(frozen=True)
class StandardTransform:
    """The parameters of open_clip's standard transform: output (H, W), per-channel mean and std."""

    size: tuple[int, int]
    mean: tuple[float, ...]
    std: tuple[float, ...]


def standard_transform(preprocess) -> StandardTransform | None:
    """The parameters when ``preprocess`` is open_clip's Resize, CenterCrop, convert, ToTensor, Normalize to a
    square size with bicubic interpolation (what :func:`pil_bicubic_resize` reproduces), else None."""
    from torchvision import transforms as T

    steps = list(getattr(preprocess, "transforms", []))
    names = [type(t).__name__ for t in steps]
    if names != ["Resize", "CenterCrop", "MaybeConvertMode", "MaybeToTensor", "Normalize"]:
        return None
    resize, crop, normalize = steps[0], steps[1], steps[4]
    size = resize.size if isinstance(resize.size, int) else (resize.size[0] if len(resize.size) == 1 else None)
    if not isinstance(resize, T.Resize) or size is None or tuple(crop.size) != (size, size):
        return None
    if resize.interpolation != T.InterpolationMode.BICUBIC:
        return None
    return StandardTransform((size, size), tuple(normalize.mean), tuple(normalize.std))


def _bicubic(x: float) -> float:
    """Pillow's bicubic kernel (a = -0.5)."""
    a = -0.5
    x = abs(x)
    if x < 1.0:
        return ((a + 2.0) * x - (a + 3.0)) * x * x + 1
    if x < 2.0:
        return (((x - 5) * x + 8) * x - 4) * a
    return 0.0


@lru_cache(maxsize=32)
def resample_taps(in_size: int, out_size: int) -> tuple[np.ndarray, np.ndarray]:
    """Pillow's ``precompute_coeffs`` + ``normalize_coeffs_8bpc`` for bicubic: (out, K) source indices and
    integer weights (scaled by 2**22; unused taps have weight 0)."""
    scale = filterscale = in_size / out_size
    filterscale = max(filterscale, 1.0)
    support = 2.0 * filterscale
    ksize = int(math.ceil(support)) * 2 + 1
    index = np.zeros((out_size, ksize), np.int64)
    weight = np.zeros((out_size, ksize), np.int32)
    inverse = 1.0 / filterscale
    for xx in range(out_size):
        center = (xx + 0.5) * scale
        xmin = max(int(center - support + 0.5), 0)
        count = min(int(center + support + 0.5), in_size) - xmin
        k = [_bicubic((x + xmin - center + 0.5) * inverse) for x in range(count)]
        total = 0.0
        for w in k:  # summed in order, as Pillow does
            total += w
        for x, w in enumerate(k):
            w = w / total if total != 0.0 else w
            weight[xx, x] = int(-0.5 + w * (1 << PRECISION_BITS)) if w < 0 else int(0.5 + w * (1 << PRECISION_BITS))
            index[xx, x] = xmin + x
        index[xx, count:] = xmin
    return index, weight


def _resample_axis(x, dim: int, out_size: int):
    """One Pillow pass along ``dim`` (1: rows, 2: columns) of an int32 batch (N, H, W, C) of pixels 0..255:
    the fixed-point sum rounded (``+ 2**21``, then ``>> 22``: a floor, as C's arithmetic shift) and clipped.

    The sums are Pillow's own int32 sums (below 2**31 by its choice of precision), exact on any device.
    """
    import torch

    index, weight = (torch.from_numpy(a).to(x.device) for a in resample_taps(x.shape[dim], out_size))
    x = x.movedim(dim, 0).contiguous()  # the resampled axis outermost: each tap gathers whole contiguous blocks
    acc = None
    for tap in range(index.shape[1]):
        term = x.index_select(0, index[:, tap]).mul_(weight[:, tap].view(-1, 1, 1, 1))
        acc = term.add_(1 << (PRECISION_BITS - 1)) if acc is None else acc.add_(term)
    return acc.bitwise_right_shift_(PRECISION_BITS).clamp_(0, 255).movedim(0, dim)


def pil_bicubic_resize(images, size: int):
    """Square uint8 images (N, S, S, C) as a tensor, resized to (N, size, size, C) uint8 exactly as PIL's bicubic."""
    import torch

    x = images.to(torch.int32)
    if x.shape[2] != size:
        x = _resample_axis(x, 2, size)
    if x.shape[1] != size:
        x = _resample_axis(x, 1, size)
    return x.to(torch.uint8)


__all__ = ["StandardTransform", "pil_bicubic_resize", "resample_taps", "standard_transform"]
