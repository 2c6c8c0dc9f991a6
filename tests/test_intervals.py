"""Properties of the report's intervals over arbitrary count grids (hypothesis): they contain the
value, stay in range, never collapse (also at 0/n and n/n), and narrow with the confidence level."""

import numpy as np
from hypothesis import given, settings, strategies as st

from lerobot_care.evaluation import metrics as M


@st.composite
def grids(draw):
    """1-3 tasks, each 1-15 steps of 1-10 episodes, success counts biased towards 0 and n."""
    tasks = []
    for _ in range(draw(st.integers(1, 3))):
        steps = draw(st.integers(1, 15))
        n = np.array(draw(st.lists(st.integers(1, 10), min_size=steps, max_size=steps)))
        k = np.array([draw(st.sampled_from([0, int(m), draw(st.integers(0, int(m)))])) for m in n])
        tasks.append((k, n))
    return tasks


def _replicates(tasks, kind, seed):
    rng = np.random.default_rng(seed)
    if kind == "bottom10":
        return M.bottom_k_replicates(tasks, 0.10, 300, rng)
    if kind == "mean":
        return M.mean_over_steps_replicates(tasks, 300, rng)
    return M.pooled_replicates(np.concatenate([k for k, _ in tasks]), np.concatenate([n for _, n in tasks]), 300, rng)


@settings(max_examples=60, deadline=None)
@given(grids(), st.sampled_from(["bottom10", "mean", "pooled"]), st.integers(0, 2**16))
def test_intervals_contain_the_value_and_never_collapse(tasks, kind, seed):
    rep = _replicates(tasks, kind, seed)
    lo95, hi95 = rep.interval(0.95)
    lo90, hi90 = rep.interval(0.90)
    assert 0.0 <= lo95 <= rep.point <= hi95 <= 1.0
    assert hi95 - lo95 > 0.0  # 0/n and n/n cells keep their uncertainty
    assert lo95 <= lo90 and hi90 <= hi95
    if rep.point == 0.0:
        assert lo95 == 0.0
    if rep.point == 1.0:
        assert hi95 == 1.0
    assert rep.hi_shift >= 0.0 and rep.lo_shift == 0.0


@settings(max_examples=40, deadline=None)
@given(grids(), st.integers(0, 2**16))
def test_paired_difference_of_a_method_with_itself_straddles_zero(tasks, seed):
    rng = np.random.default_rng(seed)
    joint = [np.stack([k, np.zeros_like(k), np.zeros_like(k), n - k], axis=-1) for k, n in tasks]  # identical
    a, b = M.paired_bottom_k_replicates(joint, 0.10, 300, rng)
    d = a - b
    lo, hi = d.interval(0.95, -1.0, 1.0)
    assert d.point == 0.0 and lo < 0.0 < hi
