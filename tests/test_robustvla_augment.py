"""RobustVLA's eight arms: contract (shape, dtype, range, no mutation, seeding) and what each one does."""

import pytest
import torch

from lerobot_care.robustvla.augment import ARMS, apply_arm
from lerobot_care.robustvla.config import DEFAULT_ARMS


def _images(shape, seed=0):
    return torch.rand(shape, generator=torch.Generator().manual_seed(seed))


def _gen(seed=1):
    return torch.Generator().manual_seed(seed)


def test_the_arms_are_the_reference_set_in_its_order():
    assert list(ARMS) == list(DEFAULT_ARMS) and len(ARMS) == 8 and DEFAULT_ARMS[-1] == "none"


@pytest.mark.parametrize("shape", [(3, 3, 32, 40), (2, 2, 3, 24, 24)], ids=["BCHW", "BTCHW"])
@pytest.mark.parametrize("name", list(ARMS))
def test_arm_contract(name, shape):
    x = _images(shape)
    before = x.clone()
    out = apply_arm(name, x, generator=_gen())
    assert out.shape == x.shape and out.dtype == x.dtype
    assert out.min() >= 0 and out.max() <= 1
    assert torch.equal(x, before)  # the input is never modified
    assert torch.equal(out, apply_arm(name, x, generator=_gen()))  # all randomness from the generator
    if name == "none":
        assert torch.equal(out, x)
    else:
        assert not torch.equal(out, x)


@pytest.mark.parametrize("name", list(ARMS))
def test_parameters_are_per_sample_and_shared_by_its_frames(name):
    frame = _images((3, 1, 3, 24, 24))
    out = apply_arm(name, frame.expand(3, 2, 3, 24, 24).contiguous(), generator=_gen())
    assert torch.equal(out[:, 0], out[:, 1])  # both frames of a sample get the same transform


def test_light_intensity_is_one_gain_per_sample():
    x = 0.2 + 0.2 * _images((4, 3, 16, 16))  # in [0.2, 0.4]: no clipping for gains <= 2
    out = apply_arm("light_intensity", x, generator=_gen())
    gain = out / x
    assert torch.allclose(gain, gain[:, :1, :1, :1].expand_as(gain), atol=1e-5)
    assert ((gain[:, 0, 0, 0] >= 0.5) & (gain[:, 0, 0, 0] <= 2.0)).all()


def test_shadow_darkens_one_rectangle_of_a_sixteenth_to_a_quarter_of_the_frame():
    x = torch.full((6, 3, 32, 32), 0.8)
    out = apply_arm("shadow", x, generator=_gen())
    assert (out <= x).all()
    dark = (out < x).all(dim=1).float().mean(dim=(1, 2))
    assert ((dark >= 1 / 16 - 0.04) & (dark <= 1 / 4 + 0.04)).all()


def test_shift_is_an_integer_translation_with_a_black_border():
    h = w = 20
    x = (torch.arange(h * w, dtype=torch.float32).view(1, 1, h, w) + 1) / (h * w + 1)
    x = x.expand(5, 3, h, w).contiguous()
    out = apply_arm("shift", x, generator=_gen())
    for i in range(5):
        matches = []
        for dy in range(-2, 3):  # int(0.1 * 20) = 2
            for dx in range(-2, 3):
                ref = torch.zeros_like(x[i])
                ys, yd = (slice(0, h - dy), slice(dy, h)) if dy >= 0 else (slice(-dy, h), slice(0, h + dy))
                xs, xd = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
                ref[:, yd, xd] = x[i][:, ys, xs]
                matches.append(torch.equal(out[i], ref))
        assert sum(matches) == 1


def test_rotation_samples_input_pixels_nearest_neighbour():
    h = w = 24
    x = ((torch.arange(h * w, dtype=torch.float32).view(1, 1, h, w) + 1) / (h * w + 1)).expand(4, 3, h, w)
    out = apply_arm("rotation", x.contiguous(), generator=_gen())
    allowed = set(x[0, 0].flatten().tolist()) | {0.0}
    assert set(out.flatten().tolist()) <= allowed


def test_blur_kernels_sum_to_one_inside_the_frame():
    x = torch.full((8, 3, 64, 64), 0.5)
    out = apply_arm("blur", x, generator=_gen())
    torch.testing.assert_close(out[..., 16:-16, 16:-16], x[..., 16:-16, 16:-16])
    assert (out[..., 0, 0] < 0.5).all()  # zero padding darkens the corners, as in the reference


def test_scratch_and_stain_paint_two_colours_over_the_frame():
    x = torch.full((4, 3, 48, 48), 0.5)
    out = apply_arm("scratch_stain", x, generator=_gen())
    changed = (out != x).any(dim=1)
    assert (changed.flatten(1).sum(dim=1) > 0).all()
    assert (changed.flatten(1).float().mean(dim=1) < 0.5).all()


def test_unknown_arm_lists_the_valid_ones():
    with pytest.raises(ValueError, match="unknown RobustVLA arm 'fog'.*light_intensity, light_direction"):
        apply_arm("fog", _images((1, 3, 8, 8)))
