"""The four image perturbations, applied to every camera key of an observation as pure seeded transforms.

Every key starting with ``observation.image`` holding a tensor is a camera; each is corrupted
independently and comes back as a new tensor of the same shape, dtype and device. Other entries are
shared by reference and never modified. Values follow the paper's Appendix "Perturbation
Implementation", which adapts the image corruptions of Zeng et al. (2024).

Layouts: float images in [0, 1] (what ``lerobot-eval`` delivers after ``preprocess_observation``,
(B, 3, H, W)) and integer images in [0, 255], channel-first (..., 3, H, W) or channel-last (..., H, W, 3).
The channel axis is the one of size 3; when both candidate axes have size 3 the tie goes to
channel-first for float images (LeRobot's layout) and channel-last for integer ones (raw env frames).

ImageNet normalization: X-VLA's LIBERO env preprocessor (``make_xvla_libero_pre_post_processors`` in
lerobot/policies/xvla/processor_xvla.py: ``LiberoProcessorStep`` then
``XVLAImageNetNormalizeProcessorStep``) normalizes images before the policy preprocessor runs, so the
"observation after env preprocessing" holds (x - mean) / std rather than x. Pass
``image_normalization=(mean, std)`` and the value-dependent transforms un-normalize to [0, 1],
perturb, and re-normalize; a blackout then yields (0 - mean) / std, the normalized value of black,
not 0 (which would be the mean colour). Without it a float image outside [0, 1] is refused.
packet_loss only copies pixel values, which commutes with the per-channel affine map, so it works
in whatever space the image is in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, NamedTuple

import cv2
import numpy as np
import torch
from torch import Tensor

from lerobot_care.perturbations.base import Transform
from lerobot_care.perturbations.bounds import StateBounds

IMAGE_PREFIX = "observation.image"  # matches observation.image and observation.images.<cam>
# lerobot/utils/constants.py IMAGENET_STATS, as X-VLA's env preprocessor applies it.
IMAGENET_NORMALIZATION = ((0.485, 0.456, 0.406), (0.229, 0.224, 0.225))
_RANGE_TOL = 1e-4  # slack for float error when checking (and clamping to) [0, 1]

Normalization = tuple[tuple[float, ...], tuple[float, ...]]


# --- helpers shared by the transforms ---------------------------------------------------------------


def image_keys(perturbation_id: str, obs: dict) -> list[str]:
    """The camera keys of ``obs``, in insertion order; none is an error, never a silent no-op."""
    if not isinstance(obs, dict):
        raise ValueError(f"{perturbation_id!r} expects an observation dict, got {type(obs).__name__}")
    keys = [k for k in obs if isinstance(k, str) and k.startswith(IMAGE_PREFIX)]
    if not keys:
        raise ValueError(
            f"perturbation {perturbation_id!r} corrupts the image modality, but the observation has no "
            f"image key ({IMAGE_PREFIX}*); its keys are {sorted(map(str, obs))}"
        )
    for k in keys:
        x = obs[k]
        if not isinstance(x, Tensor) or x.ndim < 3 or x.dtype == torch.bool or x.dtype.is_complex:
            raise ValueError(
                f"{perturbation_id!r}: {k!r} must be a real image tensor (..., 3, H, W) or (..., H, W, 3), "
                f"got {type(x).__name__} {getattr(x, 'dtype', '')} {tuple(getattr(x, 'shape', ()))}"
            )
    return keys


def channel_axis(x: Tensor) -> int:
    """-3 for channel-first (..., 3, H, W), -1 for channel-last (..., H, W, 3)."""
    first, last = x.shape[-3] == 3, x.shape[-1] == 3
    if first and last:
        return -3 if x.dtype.is_floating_point else -1
    if first:
        return -3
    if last:
        return -1
    raise ValueError(
        f"cannot find the channel axis of an image of shape {tuple(x.shape)}: neither dim -3 nor -1 is 3"
    )


def _check_normalization(value) -> Normalization | None:
    """(mean, std) as tuples of floats; accepts flat or nested sequences (e.g. IMAGENET_STATS' (c,1,1))."""
    if value is None:
        return None
    try:
        mean, std = value
        mean = tuple(float(v) for v in np.asarray(mean, dtype=np.float64).reshape(-1))
        std = tuple(float(v) for v in np.asarray(std, dtype=np.float64).reshape(-1))
    except (TypeError, ValueError) as err:
        raise ValueError(
            f"image_normalization must be (mean, std), sequences of floats, got {value!r}"
        ) from err
    if len(mean) != len(std) or not mean:
        raise ValueError(
            f"image_normalization mean and std must have the same non-zero length, got {value!r}"
        )
    if not all(math.isfinite(v) for v in mean) or not all(math.isfinite(s) and s > 0 for s in std):
        raise ValueError(f"image_normalization needs finite means and finite std > 0, got {value!r}")
    return mean, std


def _stats(x: Tensor, stats: tuple[float, ...], dtype: torch.dtype) -> Tensor:
    """Per-channel ``stats`` shaped to broadcast over ``x``'s channel axis."""
    axis = channel_axis(x)
    if len(stats) != x.shape[axis]:
        raise ValueError(
            f"image_normalization has {len(stats)} channels, image {tuple(x.shape)} has {x.shape[axis]}"
        )
    t = torch.tensor(stats, dtype=dtype, device=x.device)
    return t.view(-1, 1, 1) if axis == -3 else t


def to_display_range(
    perturbation_id: str, key: str, x: Tensor, norm: Normalization | None
) -> tuple[Tensor, float]:
    """The image in its display range [0, x_max] and x_max: 1 for float images, 255 for integer ones.

    Float images come back as float32 or float64 (un-normalized first when ``norm`` is set);
    integer images come back unchanged. A float image outside [0, 1] is refused.
    """
    if not x.dtype.is_floating_point:
        if norm is not None:
            raise ValueError(
                f"{perturbation_id!r}: image_normalization applies to float images, {key!r} is {x.dtype}"
            )
        return x, 255.0
    work = torch.float64 if x.dtype == torch.float64 else torch.float32
    y = x.to(work)
    if norm is not None:
        y = y * _stats(x, norm[1], work) + _stats(x, norm[0], work)
    if y.numel():
        lo, hi = float(y.min()), float(y.max())
        if lo < -_RANGE_TOL or hi > 1 + _RANGE_TOL:
            hint = "check image_normalization" if norm is not None else "pass image_normalization=(mean, std)"
            raise ValueError(
                f"{perturbation_id!r}: float image {key!r} must lie in [0, 1] "
                f"(after un-normalizing), got min={lo:.4g}, max={hi:.4g}; for normalized images {hint}"
            )
    return y.clamp(0.0, 1.0), 1.0


def from_display_range(y: Tensor, like: Tensor, norm: Normalization | None) -> Tensor:
    """Inverse of ``to_display_range``: back to ``like``'s dtype, device and (normalized) space.

    Integer images are rounded to nearest, ties to even, before the cast (a plain cast would
    truncate float noise such as 254.99999 to 254).
    """
    if not like.dtype.is_floating_point:
        return y.round().clamp(0, 255).to(like.dtype)
    if norm is not None:
        y = (y - _stats(like, norm[0], y.dtype)) / _stats(like, norm[1], y.dtype)
    return y.to(like.dtype)


def _to_nhwc(x: Tensor) -> np.ndarray:
    """(..., 3, H, W) or (..., H, W, 3) tensor -> contiguous (N, H, W, 3) CPU array (a copy)."""
    if channel_axis(x) == -3:
        x = x.movedim(-3, -1)
    x = x.reshape(-1, *x.shape[-3:]).detach().cpu()
    if x.dtype in (torch.bfloat16, torch.float16):
        x = x.float()  # NumPy has no bfloat16; float32 holds both exactly
    return np.array(x.numpy(), copy=True, order="C")  # never a view: callers write into it


def _from_nhwc(a: np.ndarray, like: Tensor) -> Tensor:
    """Inverse of ``_to_nhwc``: back to ``like``'s layout, shape, device (dtype left to the caller)."""
    t = torch.from_numpy(a).to(like.device)
    if channel_axis(like) == -3:
        lead, (c, h, w) = like.shape[:-3], like.shape[-3:]
        return t.reshape(*lead, h, w, c).movedim(-1, -3)
    return t.reshape(like.shape)


def _map_images(perturbation_id: str, obs: dict, fn) -> dict:
    """New dict with ``fn(key, image)`` in place of every camera image."""
    keys = image_keys(perturbation_id, obs)
    return {**obs, **{k: fn(k, obs[k]) for k in keys}}


# --- blackout ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Blackout(Transform):
    """Every image value becomes 0 (black), in the display range (Appendix, "Blackout")."""

    id: ClassVar[str] = "blackout"
    modalities: ClassVar[frozenset[str]] = frozenset({"image"})
    image_normalization: Normalization | None = None  # (mean, std) when images are normalized, else None

    def __post_init__(self) -> None:
        object.__setattr__(self, "image_normalization", _check_normalization(self.image_normalization))

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        norm = self.image_normalization

        def black(key: str, x: Tensor) -> Tensor:
            unit, _ = to_display_range(self.id, key, x, norm)
            return from_display_range(torch.zeros_like(unit), x, norm)

        return _map_images(self.id, obs, black)


# --- overexposure -----------------------------------------------------------------------------------

PAPER_ALPHA = 0.90  # Appendix, "Overexposure"


@dataclass(frozen=True)
class Overexposure(Transform):
    """x' = (1 - alpha) x + alpha x_max, clipped to [0, x_max] and cast back (Appendix, "Overexposure")."""

    id: ClassVar[str] = "overexposure"
    modalities: ClassVar[frozenset[str]] = frozenset({"image"})
    alpha: float = PAPER_ALPHA  # blend weight of white, paper: 0.90
    image_normalization: Normalization | None = None

    def __post_init__(self) -> None:
        a = self.alpha
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0 <= a <= 1:
            raise ValueError(f"overexposure alpha must be a number in [0, 1], got {self.alpha!r}")
        object.__setattr__(self, "image_normalization", _check_normalization(self.image_normalization))

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        norm, a = self.image_normalization, float(self.alpha)

        def expose(key: str, x: Tensor) -> Tensor:
            unit, x_max = to_display_range(self.id, key, x, norm)
            work = unit.to(torch.float64) if not unit.dtype.is_floating_point else unit
            # x + a (x_max - x) is (1 - a) x + a x_max, written so that x_max maps to x_max exactly and
            # integer results land on exact halves (0 -> 229.5 -> 230) instead of float noise around them.
            return from_display_range((work + a * (x_max - work)).clamp(0, x_max), x, norm)

        return _map_images(self.id, obs, expose)


# --- motion blur ------------------------------------------------------------------------------------

PAPER_KERNEL_LENGTH = 41  # Appendix, "Motion blur"
PAPER_MAX_ANGLE = 45.0  # directions drawn from U[-45, 45] degrees


def line_kernel(length: int, angle_deg: float) -> np.ndarray:
    """A (length, length) float64 kernel: a line through the centre at ``angle_deg``, summing to 1.

    Angle 0 is a horizontal line; positive angles turn it counter-clockwise as displayed
    (OpenCV's ``getRotationMatrix2D`` convention). The line is drawn horizontally, rotated with
    bilinear interpolation about the centre, then normalized. It is symmetric under a half turn,
    so ``cv2.filter2D``'s correlation equals convolution with it.
    """
    if isinstance(length, bool) or not isinstance(length, int) or length < 1:
        raise ValueError(f"motion blur kernel length must be an integer >= 1, got {length!r}")
    if isinstance(angle_deg, bool) or not isinstance(angle_deg, (int, float)) or not math.isfinite(angle_deg):
        raise ValueError(f"motion blur angle must be a finite number of degrees, got {angle_deg!r}")
    k = np.zeros((length, length), dtype=np.float64)
    k[(length - 1) // 2, :] = 1.0
    c = (length - 1) / 2.0
    rot = cv2.getRotationMatrix2D((c, c), float(angle_deg), 1.0)
    k = cv2.warpAffine(k, rot, (length, length), flags=cv2.INTER_LINEAR)
    return k / k.sum()


def sample_angles(generator: torch.Generator, n: int, max_angle: float = PAPER_MAX_ANGLE) -> Tensor:
    """``n`` blur directions in degrees, uniform on [-max_angle, max_angle] (float64, CPU).

    This is the only draw ``MotionBlur`` makes: one call per camera key, ``n`` = images in the batch.
    """
    u = torch.rand(n, generator=generator, dtype=torch.float64, device=generator.device).cpu()
    return (2.0 * u - 1.0) * max_angle


@dataclass(frozen=True)
class MotionBlur(Transform):
    """Line-kernel blur at a random angle per image, on the 8-bit image (Appendix, "Motion blur").

    Each image is converted to 8 bits (float: round(255 x)), filtered with ``cv2.filter2D`` and
    ``line_kernel(kernel_length, angle)`` (float output, OpenCV's default BORDER_REFLECT_101),
    clipped to [0, 255], and restored: float images as value / 255 (not re-quantized), integer
    images rounded to nearest. Angles come from ``sample_angles``, one per image.
    """

    id: ClassVar[str] = "motion_blur"
    modalities: ClassVar[frozenset[str]] = frozenset({"image"})
    kernel_length: int = PAPER_KERNEL_LENGTH  # paper: 41
    max_angle: float = PAPER_MAX_ANGLE  # angles ~ U[-max_angle, max_angle] degrees, paper: 45
    image_normalization: Normalization | None = None

    def __post_init__(self) -> None:
        n = self.kernel_length
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"motion_blur kernel_length must be an integer >= 1, got {n!r}")
        m = self.max_angle
        if isinstance(m, bool) or not isinstance(m, (int, float)) or not (math.isfinite(m) and m >= 0):
            raise ValueError(f"motion_blur max_angle must be a finite number >= 0 (degrees), got {m!r}")
        object.__setattr__(self, "image_normalization", _check_normalization(self.image_normalization))

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        norm = self.image_normalization

        def blur(key: str, x: Tensor) -> Tensor:
            unit, x_max = to_display_range(self.id, key, x, norm)
            imgs = _to_nhwc(unit)
            img8 = np.rint(imgs * 255.0) if x_max == 1.0 else np.clip(imgs, 0, 255)
            img8 = img8.astype(np.uint8)
            angles = sample_angles(generator, img8.shape[0], self.max_angle).tolist()
            out = np.empty(img8.shape, dtype=np.float32)
            for i, angle in enumerate(angles):
                k = line_kernel(self.kernel_length, angle)
                out[i] = cv2.filter2D(img8[i], cv2.CV_32F, k).reshape(img8.shape[1:])
            np.clip(out, 0.0, 255.0, out=out)
            restored = _from_nhwc(out, unit)  # float32 in [0, 255]
            return from_display_range(restored / 255.0 if x_max == 1.0 else restored, x, norm)

        return _map_images(self.id, obs, blur)


# --- packet loss ------------------------------------------------------------------------------------

PAPER_N_RECTS = 20  # Appendix, "Packet loss": stale rectangles per image
PAPER_RECT_HEIGHT = (10, 24)  # inclusive, before clipping at the border
PAPER_RECT_WIDTH = (150, 199)  # inclusive, before clipping at the border
PAPER_N_BLOCKS = 2 * 700  # local block artifacts per image
PAPER_BLOCK_MODULUS = 10  # block height = y mod 10, width = x mod 10


class PacketLayout(NamedTuple):
    """The random draws of packet_loss for N images; all int64 CPU tensors."""

    rects: Tensor  # (N, n_rects, 4): top y, left x, height, width (before clipping)
    blocks: Tensor  # (N, n_blocks, 2): y, x of each block's upper-left corner


def sample_packet_layout(
    generator: torch.Generator,
    n: int,
    height: int,
    width: int,
    *,
    n_rects: int = PAPER_N_RECTS,
    rect_height: tuple[int, int] = PAPER_RECT_HEIGHT,
    rect_width: tuple[int, int] = PAPER_RECT_WIDTH,
    n_blocks: int = PAPER_N_BLOCKS,
) -> PacketLayout:
    """Draw the rectangles and block corners of ``n`` images of ``height`` x ``width``.

    Corners are uniform over the pixels; rectangle sizes uniform over the inclusive ranges. Draw
    order: rectangle y, x, height, width, then block y, x, each one tensor over all n images.
    """
    dev = generator.device

    def draw(lo: int, hi_exclusive: int, count: int) -> Tensor:
        return torch.randint(lo, hi_exclusive, (n, count), generator=generator, device=dev).cpu()

    rects = torch.stack(
        [draw(0, height, n_rects), draw(0, width, n_rects),
         draw(rect_height[0], rect_height[1] + 1, n_rects), draw(rect_width[0], rect_width[1] + 1, n_rects)],
        dim=-1,
    )
    blocks = torch.stack([draw(0, height, n_blocks), draw(0, width, n_blocks)], dim=-1)
    return PacketLayout(rects, blocks)


def apply_packet_layout(
    image: np.ndarray, stale: np.ndarray, rects, blocks, modulus: int = PAPER_BLOCK_MODULUS
) -> None:
    """Corrupt one (H, W, C) ``image`` in place: stale rectangles, then block artifacts, in draw order.

    ``rects`` (R, 4) and ``blocks`` (K, 2) are integer tensors or arrays, as in ``PacketLayout``.
    Rectangles (rows of ``rects``: y, x, h, w) copy ``stale[y:y+h, x:x+w]``, clipped at the border.
    Blocks (rows of ``blocks``: y, x) fill ``image[y:y+y%m, x:x+x%m]`` with ``image[y, x]`` read at
    the moment the block is written, i.e. after the rectangles and every earlier block; a
    coordinate that is a multiple of m gives an empty block.
    """
    for y, x, h, w in rects.tolist():
        image[y : y + h, x : x + w] = stale[y : y + h, x : x + w]
    for y, x in blocks.tolist():
        h, w = y % modulus, x % modulus
        if h and w:
            image[y : y + h, x : x + w] = image[y, x]


def _check_range(name: str, value) -> tuple[int, int]:
    ok = (
        isinstance(value, (tuple, list)) and len(value) == 2
        and all(isinstance(v, int) and not isinstance(v, bool) for v in value)
        and 1 <= value[0] <= value[1]
    )
    if not ok:
        raise ValueError(
            f"packet_loss {name} must be (min, max) integers with 1 <= min <= max, got {value!r}"
        )
    return int(value[0]), int(value[1])


def _check_count(name: str, value, minimum: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"packet_loss {name} must be an integer >= {minimum}, got {value!r}")


@dataclass(frozen=True)
class PacketLoss(Transform):
    """Stale rectangles from the last clean frame, then local block artifacts (Appendix, "Packet loss").

    ``clean`` is the most recent clean observation of the same env rows (same keys and shapes): the
    caller keeps it (the transform holds no state). Rectangles are copied only from ``clean``; with
    ``clean=None`` the stale source is the current image itself, so the rectangles change nothing
    and only the blocks remain. Draws come from ``sample_packet_layout``, one call per camera key.
    ``image_normalization`` is accepted for a uniform interface and has no effect (copies commute
    with normalization).
    """

    id: ClassVar[str] = "packet_loss"
    modalities: ClassVar[frozenset[str]] = frozenset({"image"})
    needs_clean: ClassVar[bool] = True  # stale rectangles come from the last clean frame
    n_rects: int = PAPER_N_RECTS  # paper: 20
    rect_height: tuple[int, int] = PAPER_RECT_HEIGHT  # inclusive, paper: 10-24 px
    rect_width: tuple[int, int] = PAPER_RECT_WIDTH  # inclusive, paper: 150-199 px
    n_blocks: int = PAPER_N_BLOCKS  # paper: 2 x 700
    block_modulus: int = PAPER_BLOCK_MODULUS  # paper: 10
    image_normalization: Normalization | None = None

    def __post_init__(self) -> None:
        _check_count("n_rects", self.n_rects, 0)
        _check_count("n_blocks", self.n_blocks, 0)
        _check_count("block_modulus", self.block_modulus, 1)
        object.__setattr__(self, "rect_height", _check_range("rect_height", self.rect_height))
        object.__setattr__(self, "rect_width", _check_range("rect_width", self.rect_width))
        object.__setattr__(self, "image_normalization", _check_normalization(self.image_normalization))

    def _apply(self, obs: dict, generator: torch.Generator, bounds: StateBounds | None, clean: dict | None) -> dict:
        if clean is not None and not isinstance(clean, dict):
            raise ValueError(
                f"{self.id!r}: clean must be the last clean observation dict or None, got {clean!r}"
            )

        def corrupt(key: str, x: Tensor) -> Tensor:
            stale = x if clean is None else clean.get(key)
            if not isinstance(stale, Tensor) or stale.shape != x.shape:
                raise ValueError(
                    f"{self.id!r}: the clean observation must hold {key!r} with shape {tuple(x.shape)}, got "
                    f"{type(stale).__name__} {tuple(getattr(stale, 'shape', ()))}"
                )
            imgs, stale_imgs = _to_nhwc(x), _to_nhwc(stale.to(x.dtype))
            n, h, w, _ = imgs.shape
            layout = sample_packet_layout(
                generator, n, h, w, n_rects=self.n_rects, rect_height=self.rect_height,
                rect_width=self.rect_width, n_blocks=self.n_blocks,
            )
            for i in range(n):
                apply_packet_layout(
                    imgs[i], stale_imgs[i], layout.rects[i], layout.blocks[i], self.block_modulus
                )
            return _from_nhwc(imgs, x).to(x.dtype)

        return _map_images(self.id, obs, corrupt)
