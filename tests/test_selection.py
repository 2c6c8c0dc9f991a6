"""The CARE rule (Algorithm 1) on hand-computed chunks, plus hypothesis invariants."""

import math

import pytest
import torch
from hypothesis import given, settings, strategies as st

from lerobot_care.care.selection import select_execution_length


def _chunk(rows):
    """(1, K, D) tensor from a list of per-step action lists."""
    return torch.tensor([rows], dtype=torch.float32)


def test_per_step_discrepancy_and_discounted_curve_match_hand_computation():
    # Step 0: a=(1,0), â=(0,1): ||a-â|| = sqrt2, ||a||+||â|| = 2 -> r0 = sqrt2/2.
    # Step 1: a=(2,0), â=(2,0): r1 = 0.  Step 2: a=(3,4), â=(0,0): r2 = 5/5 = 1 (eps=0 limit).
    a = _chunk([[1, 0], [2, 0], [3, 4]])
    ref = _chunk([[0, 1], [2, 0], [0, 0]])
    lengths, curve = select_execution_length(a, ref, tau=10.0, gamma=0.5, max_length=3, eps=1e-12)
    r0 = math.sqrt(2) / 2
    expected = [r0, r0, r0 + 0.25 * 1.0]
    assert curve.shape == (1, 3)
    assert curve[0].tolist() == pytest.approx(expected, rel=1e-6)
    assert lengths.tolist() == [3]


def test_equality_at_tau_is_accepted():
    # r = 1 at every step (reference is zero): R_h = 1 + 0.5 + 0.25 ... ; tau exactly R_2 = 1.5.
    a = _chunk([[1.0], [1.0], [1.0], [1.0]])
    ref = torch.zeros_like(a)
    lengths, curve = select_execution_length(a, ref, tau=1.5, gamma=0.5, max_length=4, eps=0.0)
    assert curve[0].tolist() == pytest.approx([1.0, 1.5, 1.75, 1.875])
    assert lengths.tolist() == [2]


def test_first_step_over_tau_gives_one():
    a = _chunk([[1.0], [1.0], [1.0]])
    ref = torch.zeros_like(a)  # r0 = 1 > tau
    lengths, _ = select_execution_length(a, ref, tau=0.5, gamma=0.85, max_length=3)
    assert lengths.tolist() == [1]


def test_identical_chunks_give_h_max():
    a = torch.randn(3, 10, 7)
    lengths, curve = select_execution_length(a, a.clone(), tau=1e-9, gamma=0.85, max_length=5)
    assert lengths.tolist() == [5, 5, 5]
    assert torch.all(curve == 0)


def test_cold_start_returns_init_length_and_zero_curve():
    a = torch.randn(2, 10, 3)
    lengths, curve = select_execution_length(a, None, tau=1.0, gamma=0.85, max_length=5, init_length=3)
    assert lengths.tolist() == [3, 3]
    assert lengths.dtype == torch.long
    assert curve.shape == (2, 5) and torch.all(curve == 0)


def test_batch_of_mixed_cases():
    k, d = 4, 1
    same = torch.ones(1, k, d)
    far = torch.ones(1, k, d)
    zeros = torch.zeros(1, k, d)
    # row 0 identical -> 4; row 1 r=1 each step, gamma=1, tau=2 -> 2; row 2 r0 = 1 > 0.5? tau is shared:
    chunk = torch.cat([same, far, far])
    ref = torch.cat([same, zeros, -far])  # row 2: a=1, â=-1: r = 2/2 = 1 every step as well
    lengths, curve = select_execution_length(chunk, ref, tau=2.0, gamma=1.0, max_length=4, eps=0.0)
    assert lengths.tolist() == [4, 2, 2]
    assert curve[1].tolist() == pytest.approx([1, 2, 3, 4])


def test_only_first_max_length_steps_are_compared():
    a = torch.ones(1, 8, 2)
    ref = torch.ones(1, 8, 2)
    ref[:, 4:] = -5.0  # differs only beyond H_max=4
    lengths, _ = select_execution_length(a, ref, tau=1e-6, gamma=0.85, max_length=4)
    assert lengths.tolist() == [4]


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
@pytest.mark.parametrize("where", ["chunk", "reference"])
def test_non_finite_values_count_as_maximal_discrepancy(bad, where):
    a = torch.ones(2, 6, 3)
    ref = torch.ones(2, 6, 3)
    (a if where == "chunk" else ref)[0, 2, 1] = bad  # row 0 only, step 2 (would allow H=2 if per-step)
    lengths, curve = select_execution_length(a, ref, tau=100.0, gamma=0.85, max_length=3)
    assert lengths.tolist() == [1, 3]
    assert not torch.isnan(curve).any()
    assert torch.isinf(curve[0]).all() and torch.all(curve[1] == 0)


def test_low_precision_inputs_are_compared_in_float32():
    a = torch.randn(2, 6, 3).to(torch.bfloat16)
    lengths, curve = select_execution_length(a, a.clone(), tau=0.1, gamma=0.85, max_length=3)
    assert curve.dtype == torch.float32 and lengths.tolist() == [3, 3]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(max_length=0), "max_length=0"),
        (dict(max_length=11), "max_length=11"),
    ],
)
def test_bad_lengths_raise(kwargs, message):
    a = torch.zeros(1, 10, 2)
    with pytest.raises(ValueError, match=message):
        select_execution_length(a, a, tau=1.0, gamma=0.85, **kwargs)


def test_mismatched_reference_raises():
    with pytest.raises(ValueError, match="reference shape"):
        select_execution_length(torch.zeros(2, 10, 2), torch.zeros(2, 10, 3), tau=1.0, gamma=0.85, max_length=3)


# ---- invariants ----------------------------------------------------------------------------------
finite = st.floats(min_value=-10, max_value=10, allow_nan=False, width=32)


@st.composite
def chunk_pairs(draw):
    b = draw(st.integers(1, 4))
    h_max = draw(st.integers(1, 6))
    k = draw(st.integers(h_max, h_max + 3))
    d = draw(st.integers(1, 4))
    n = b * k * d
    a = torch.tensor(draw(st.lists(finite, min_size=n, max_size=n))).reshape(b, k, d)
    r = torch.tensor(draw(st.lists(finite, min_size=n, max_size=n))).reshape(b, k, d)
    return a, r, h_max


@settings(max_examples=150, deadline=None)
@given(chunk_pairs(), st.floats(0.01, 10), st.floats(0.05, 1.0))
def test_length_in_range_and_matches_algorithm_1_loop(pair, tau, gamma):
    a, ref, h_max = pair
    lengths, curve = select_execution_length(a, ref, tau=tau, gamma=gamma, max_length=h_max)
    assert lengths.shape == (a.shape[0],) and lengths.dtype == torch.long
    assert torch.all((lengths >= 1) & (lengths <= h_max))
    # Algorithm 1, literally (float64 loop) -- agrees except where R lands within rounding of tau.
    for b in range(a.shape[0]):
        big_r, h = 0.0, 1
        for i in range(h_max):
            x, y = a[b, i].double(), ref[b, i].double()
            big_r += gamma**i * float(torch.linalg.norm(x - y) / (torch.linalg.norm(x) + torch.linalg.norm(y) + 1e-6))
            if big_r > tau:
                break
            h = i + 1
        if all(abs(float(c) - tau) > 1e-4 for c in curve[b]):
            assert int(lengths[b]) == h


@settings(max_examples=100, deadline=None)
@given(chunk_pairs(), st.floats(0.01, 5), st.floats(0.01, 5), st.floats(0.05, 1.0))
def test_length_is_non_decreasing_in_tau(pair, tau1, tau2, gamma):
    a, ref, h_max = pair
    lo, hi = min(tau1, tau2), max(tau1, tau2)
    l_lo, _ = select_execution_length(a, ref, tau=lo, gamma=gamma, max_length=h_max)
    l_hi, _ = select_execution_length(a, ref, tau=hi, gamma=gamma, max_length=h_max)
    assert torch.all(l_lo <= l_hi)


@settings(max_examples=100, deadline=None)
@given(chunk_pairs(), st.floats(0.01, 5), st.floats(0.05, 1.0))
def test_rows_are_independent(pair, tau, gamma):
    a, ref, h_max = pair
    lengths, curve = select_execution_length(a, ref, tau=tau, gamma=gamma, max_length=h_max)
    for b in range(a.shape[0]):
        lb, cb = select_execution_length(a[b : b + 1], ref[b : b + 1], tau=tau, gamma=gamma, max_length=h_max)
        assert lb.item() == lengths[b].item()
        torch.testing.assert_close(cb[0], curve[b])
    perm = torch.randperm(a.shape[0])
    lp, _ = select_execution_length(a[perm], ref[perm], tau=tau, gamma=gamma, max_length=h_max)
    assert lp.tolist() == lengths[perm].tolist()


@settings(max_examples=80, deadline=None)
@given(chunk_pairs(), st.floats(0.01, 5), st.floats(0.05, 1.0))
def test_numpy_and_torch_paths_agree(pair, tau, gamma):
    from lerobot_care.care.selection import _rule_numpy, _rule_torch

    a, ref, h_max = pair
    a[0, 0, 0] = float("nan") if a.shape[0] > 1 else a[0, 0, 0]
    ln, cn = _rule_numpy(a, ref, tau, gamma, h_max, 1e-6)
    lt, ct = _rule_torch(a, ref, tau, gamma, h_max, 1e-6)
    torch.testing.assert_close(cn, ct, rtol=1e-5, atol=1e-5)
    near = (ct - tau).abs().min(dim=-1).values < 1e-4
    assert torch.equal(ln[~near], lt[~near])


# ---- both arithmetic paths, ties included (GPU users take the torch path) -------------------------
@pytest.mark.parametrize("path", ["_rule_numpy", "_rule_torch"])
def test_equality_at_tau_is_accepted_on_both_paths(path):
    import lerobot_care.care.selection as sel

    a = _chunk([[1.0], [1.0], [1.0], [1.0]])
    lengths, curve = getattr(sel, path)(a, torch.zeros_like(a), 1.5, 0.5, 4, 0.0)
    assert curve[0].tolist() == pytest.approx([1.0, 1.5, 1.75, 1.875])
    assert lengths.tolist() == [2]
    lengths, _ = getattr(sel, path)(a, torch.zeros_like(a), 1.0, 0.5, 4, 0.0)  # tie at R_1
    assert lengths.tolist() == [1]
    lengths, _ = getattr(sel, path)(a, torch.zeros_like(a), 1.875, 0.5, 4, 0.0)  # tie at R_Hmax
    assert lengths.tolist() == [4]


@settings(max_examples=150, deadline=None)
@given(chunk_pairs(), st.floats(0.05, 1.0), st.integers(0, 5), st.sampled_from(["_rule_numpy", "_rule_torch"]))
def test_each_path_applies_the_rule_to_its_own_curve_even_at_ties(pair, gamma, tie_at, path):
    """τ is set exactly to one of the path's own R_h values, so ties are hit on purpose."""
    import lerobot_care.care.selection as sel

    a, ref, h_max = pair
    _, probe = getattr(sel, path)(a, ref, 1.0, gamma, h_max, 1e-6)
    tau = float(probe[0, min(tie_at, h_max - 1)])
    if not math.isfinite(tau) or tau <= 0:
        return
    lengths, curve = getattr(sel, path)(a, ref, tau, gamma, h_max, 1e-6)
    for row in range(a.shape[0]):
        ok = [h for h in range(1, h_max + 1) if curve[row, h - 1] <= tau]
        assert lengths[row].item() == (max(ok) if ok else 1)
