"""The visual arms of RobustVLA's bandit: batched, seeded transforms of raw camera frames in [0, 1].

Every arm takes images shaped ``(B, ..., C, H, W)`` (``(B, C, H, W)``, or Diffusion's observation
history ``(B, T, C, H, W)``) and returns a new tensor of the same shape and dtype, in [0, 1]. Its
random parameters are drawn once per sample (dim 0), on the CPU from ``generator`` (the global torch
generator when None), and shared by every frame of that sample. The input is never modified.

The set and the parameter ranges are those of the public RobustVLA port (HongyouZhou/vla-attacker,
``prismatic/util/robust_augmentation``: the seven visual arms its ``UCBAugmentationBalancer`` uses,
plus its no-augmentation arm). That port draws one parameter set per call and works at 224 px; here
parameters are per sample, and its pixel-sized constants (blur kernels, scratch width, stain radius)
are scaled by ``min(H, W) / 224``.
"""

from __future__ import annotations

from collections.abc import Callable

import torch
import torch.nn.functional as F
from torch import Tensor

REFERENCE_SIDE = 224  # frame side the reference's pixel constants were written for


def _uniform(n: int, lo: float, hi: float, generator: torch.Generator | None) -> Tensor:
    return lo + (hi - lo) * torch.rand(n, generator=generator)


def _per_sample(values: Tensor, x: Tensor) -> Tensor:
    """(B,) -> (B, 1, ..., 1), broadcastable against x, on x's device and dtype."""
    return values.to(device=x.device, dtype=x.dtype).view(-1, *([1] * (x.dim() - 1)))


def _spatial(mask: Tensor, x: Tensor) -> Tensor:
    """(B, H, W) -> (B, 1, ..., 1, H, W), broadcastable against x (channel axis included)."""
    return mask.view(mask.shape[0], *([1] * (x.dim() - 3)), *mask.shape[1:])


def _grid(x: Tensor) -> tuple[Tensor, Tensor]:
    """Pixel row and column indices, shaped (1, H, 1) and (1, 1, W), as float32 on x's device."""
    h, w = x.shape[-2:]
    ys = torch.arange(h, device=x.device, dtype=torch.float32).view(1, h, 1)
    xs = torch.arange(w, device=x.device, dtype=torch.float32).view(1, 1, w)
    return ys, xs


def _scale(x: Tensor) -> float:
    return min(x.shape[-2:]) / REFERENCE_SIDE


def _check(x: Tensor) -> None:
    if x.dim() < 4:
        raise ValueError(f"images must be shaped (B, ..., C, H, W), got shape {tuple(x.shape)}")


def light_intensity(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Global gain f ~ U(0.5, 2.0), clipped."""
    _check(x)
    f = _uniform(x.shape[0], 0.5, 2.0, generator)
    return (x * _per_sample(f, x)).clamp(0, 1)


def light_direction(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """A radial light: gain 1 - d / d_max around a centre drawn in the middle half of the frame."""
    _check(x)
    b, (h, w) = x.shape[0], x.shape[-2:]
    cx = _uniform(b, w // 4, 3 * w // 4, generator).to(x.device).view(b, 1, 1)
    cy = _uniform(b, h // 4, 3 * h // 4, generator).to(x.device).view(b, 1, 1)
    ys, xs = _grid(x)
    dist = torch.sqrt((xs - cx) ** 2 + (ys - cy) ** 2 + 1e-8)
    gain = 1 - (dist / (dist.amax(dim=(1, 2), keepdim=True) + 1e-8)).clamp(0, 1)
    return (x * _spatial(gain, x).to(x.dtype)).clamp(0, 1)


def shadow(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """A rectangle (corner in the top-left quarter, sides W/4..W/2, H/4..H/2) darkened by U(0.3, 0.7)."""
    _check(x)
    b, (h, w) = x.shape[0], x.shape[-2:]
    x0, y0 = _uniform(b, 0, w // 2, generator), _uniform(b, 0, h // 2, generator)
    sw, sh = _uniform(b, w // 4, w // 2, generator), _uniform(b, h // 4, h // 2, generator)
    k = _uniform(b, 0.3, 0.7, generator)
    x0, y0, sw, sh, k = (v.to(x.device).view(b, 1, 1) for v in (x0, y0, sw, sh, k))
    ys, xs = _grid(x)
    inside = (xs >= x0) & (xs < x0 + sw) & (ys >= y0) & (ys < y0 + sh)
    gain = torch.where(inside, k, torch.ones_like(k))
    return (x * _spatial(gain, x).to(x.dtype)).clamp(0, 1)


GAUSSIAN_SIGMAS = (1.0, 5 / 3, 7 / 3)  # reference, at 224 px
MOTION_LENGTH = 7  # reference, at 224 px


def _gaussian_kernel(sigma: float) -> Tensor:
    size = int(6 * sigma + 1) | 1  # odd, as the reference's int(6 sigma + 1) rounded up to odd
    t = torch.arange(size, dtype=torch.float64) - size // 2
    k1 = torch.exp(-0.5 * (t / sigma) ** 2)
    k1 = k1 / k1.sum()
    return torch.outer(k1, k1)


def _motion_kernel(length: int, vertical: bool) -> Tensor:
    k = torch.zeros(length, length, dtype=torch.float64)
    if vertical:
        k[:, length // 2] = 1 / length
    else:
        k[length // 2, :] = 1 / length
    return k


def blur(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """Gaussian blur (sigma in {1, 5/3, 7/3} px) or a 7-px horizontal/vertical motion blur, 1:1.

    Zero padding at the borders, as the reference's ``conv2d(padding=k // 2)``.
    """
    _check(x)
    b = x.shape[0]
    s = _scale(x)
    gaussian = torch.rand(b, generator=generator) < 0.5
    sigma_idx = torch.randint(0, len(GAUSSIAN_SIGMAS), (b,), generator=generator)
    vertical = torch.rand(b, generator=generator) < 0.5
    length = max(3, int(round(MOTION_LENGTH * s)) | 1)
    kernels = [
        _gaussian_kernel(max(GAUSSIAN_SIGMAS[int(sigma_idx[i])] * s, 0.5))
        if gaussian[i]
        else _motion_kernel(length, bool(vertical[i]))
        for i in range(b)
    ]
    size = max(k.shape[-1] for k in kernels)
    weight = torch.zeros(b, size, size, dtype=torch.float64)
    for i, k in enumerate(kernels):
        o = (size - k.shape[-1]) // 2
        weight[i, o : o + k.shape[-1], o : o + k.shape[-1]] = k
    h, w = x.shape[-2:]
    per_sample = x[0].numel() // (h * w)  # frames x channels of one sample
    flat = x.reshape(1, b * per_sample, h, w)
    weight = weight.to(device=x.device, dtype=x.dtype).repeat_interleave(per_sample, dim=0).unsqueeze(1)
    out = F.conv2d(flat, weight, padding=size // 2, groups=b * per_sample)
    return out.reshape(x.shape).clamp(0, 1)


def scratch_stain(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """A 2-px-wide straight scratch through the frame and a stain (disc, radius 5..20 px), each in a
    random colour."""
    _check(x)
    b, c, (h, w) = x.shape[0], x.shape[-3], x.shape[-2:]
    s = _scale(x)
    px, py = _uniform(b, 0, w, generator), _uniform(b, 0, h, generator)
    theta = torch.deg2rad(_uniform(b, 0, 180, generator))
    scratch_colour = torch.rand(b, c, generator=generator)
    qx, qy = _uniform(b, 0, w, generator), _uniform(b, 0, h, generator)
    radius = _uniform(b, 5 * s, 20 * s, generator)
    stain_colour = torch.rand(b, c, generator=generator)
    px, py, qx, qy, radius = (v.to(x.device).view(b, 1, 1) for v in (px, py, qx, qy, radius))
    cos, sin = (v.to(x.device).view(b, 1, 1) for v in (torch.cos(theta), torch.sin(theta)))
    ys, xs = _grid(x)
    # distance to the line through (px, py) with direction (cos, sin); the reference's "length"
    # cancels out of its formula, so its scratch spans the whole frame too.
    line = (cos * (ys - py) - sin * (xs - px)).abs() < max(2 * s, 0.5)
    disc = torch.sqrt((xs - qx) ** 2 + (ys - qy) ** 2 + 1e-8) < radius

    def colour(cl: Tensor) -> Tensor:
        return cl.to(device=x.device, dtype=x.dtype).view(b, *([1] * (x.dim() - 4)), c, 1, 1)

    out = torch.where(_spatial(line, x), colour(scratch_colour), x)
    out = torch.where(_spatial(disc, x), colour(stain_colour), out)
    return out.clamp(0, 1)


def _remap(x: Tensor, src_x: Tensor, src_y: Tensor) -> Tensor:
    """out[..., i, j] = x[..., src_y[i, j], src_x[i, j]] per sample (integer (B, H, W) indices), 0 outside."""
    b, (h, w) = x.shape[0], x.shape[-2:]
    valid = (src_x >= 0) & (src_x < w) & (src_y >= 0) & (src_y < h)
    index = (src_y.clamp(0, h - 1) * w + src_x.clamp(0, w - 1)).view(b, 1, h * w)
    flat = x.reshape(b, -1, h * w)
    out = flat.gather(2, index.expand(-1, flat.shape[1], -1)) * valid.view(b, 1, h * w).to(x.dtype)
    return out.reshape(x.shape)


def shift(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """An integer translation of up to 10% of each side; the exposed border is black."""
    _check(x)
    b, (h, w) = x.shape[0], x.shape[-2:]
    mx, my = int(w * 0.1), int(h * 0.1)
    sx = torch.randint(-mx, mx + 1, (b,), generator=generator).to(x.device).view(b, 1, 1)
    sy = torch.randint(-my, my + 1, (b,), generator=generator).to(x.device).view(b, 1, 1)
    rows = torch.arange(h, device=x.device).view(1, h, 1)
    cols = torch.arange(w, device=x.device).view(1, 1, w)
    return _remap(x, (cols - sx).expand(b, h, w), (rows - sy).expand(b, h, w)).clamp(0, 1)


def rotation(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """A rotation by U(-30, 30) degrees about the frame centre, nearest neighbour, black corners."""
    _check(x)
    b, (h, w) = x.shape[0], x.shape[-2:]
    angle = torch.deg2rad(_uniform(b, -30.0, 30.0, generator)).to(x.device).view(b, 1, 1)
    cos, sin = torch.cos(angle), torch.sin(angle)
    ys, xs = _grid(x)
    cx, cy = w / 2.0, h / 2.0
    src_x = (xs - cx) * cos - (ys - cy) * sin + cx
    src_y = (xs - cx) * sin + (ys - cy) * cos + cy
    return _remap(x, torch.round(src_x).long(), torch.round(src_y).long()).clamp(0, 1)


def none(x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    """The no-augmentation arm: the frames themselves."""
    return x


Arm = Callable[..., Tensor]

# name -> transform, in the reference's order (see config.DEFAULT_ARMS)
ARMS: dict[str, Arm] = {
    "light_intensity": light_intensity,
    "light_direction": light_direction,
    "shadow": shadow,
    "blur": blur,
    "scratch_stain": scratch_stain,
    "shift": shift,
    "rotation": rotation,
    "none": none,
}


def apply_arm(name: str, x: Tensor, generator: torch.Generator | None = None) -> Tensor:
    if name not in ARMS:
        raise ValueError(f"unknown RobustVLA arm {name!r}; valid arms: {', '.join(ARMS)}")
    return ARMS[name](x, generator=generator)


__all__ = ["ARMS", "apply_arm"]
