"""SlidingWindowUCB: hand-computed rewards and indices, the window, and save/restore."""

import json
import math

import pytest

from lerobot_care.care.config import ConfigError
from lerobot_care.robustvla.bandit import SlidingWindowUCB

ARMS = ["a", "b", "c"]


def test_untried_arms_come_first_in_order():
    bandit = SlidingWindowUCB(ARMS)
    picks = []
    for loss in (3.0, 1.0, 2.0):
        arm = bandit.select()
        picks.append(arm)
        bandit.update(arm, loss)
    assert picks == [0, 1, 2] and bandit.counts() == [1, 1, 1]


def test_reward_is_the_clipped_standardized_improvement():
    b = SlidingWindowUCB(["a"], ema_beta=0.9, eps=1e-6)
    assert b.update(0, 2.0) == 0.0  # mu = 0 at the start: a loss above the mean earns nothing
    assert b.mu[0] == pytest.approx(1.8)  # (1 - 0.9) * 0 + 0.9 * 2
    sigma = math.sqrt(0.1 * 1.0 + 0.9 * (2.0 - 1.8) ** 2)
    assert b.sigma[0] == pytest.approx(sigma)
    assert b.update(0, 1.7) == pytest.approx((1.8 - 1.7) / (sigma + 1e-6))  # improvement: rewarded
    assert b.update(0, 5.0) == 0.0  # the loss rose: no reward
    mu = b.mu[0]
    assert b.update(0, mu - 100 * b.sigma[0]) == 1.0  # clipped to 1


def test_index_is_mean_reward_plus_exploration_bonus():
    b = SlidingWindowUCB(["a", "b"], alpha=1.0)
    b.history.extend([(0, 0.2), (0, 0.6), (1, 0.1)])
    n_total = 3
    assert b.indices() == pytest.approx(
        [0.4 + math.sqrt(math.log(n_total) / 2), 0.1 + math.sqrt(math.log(n_total) / 1)]
    )
    assert b.select() == 1  # 0.1 + 1.048 > 0.4 + 0.741: the less-pulled arm wins on its bonus


def test_arms_that_leave_the_window_are_tried_again():
    b = SlidingWindowUCB(ARMS, window=3)
    for loss in (1.0, 1.0, 1.0):
        b.update(b.select(), loss)
    b.history.clear()
    b.history.extend([(0, 0.0), (0, 0.0), (1, 0.0)])  # arm 2 slid out of the window
    assert b.counts() == [2, 1, 0] and b.select() == 2
    b.update(2, 1.0)
    assert sum(b.counts()) == 3 and b.updates == 4 and b.total_pulls == [1, 1, 2]


def test_non_finite_loss_earns_nothing_and_keeps_the_ema():
    b = SlidingWindowUCB(["a"])
    b.update(0, 2.0)
    mu, sigma = b.mu[0], b.sigma[0]
    assert b.update(0, float("nan")) == 0.0 and (b.mu[0], b.sigma[0]) == (mu, sigma)
    assert b.counts() == [2]


def test_state_round_trips_through_json_and_continues_identically():
    losses = [2.0, 1.5, 1.8, 1.2, 1.4, 1.1, 1.3, 0.9, 1.0, 0.8]
    straight = SlidingWindowUCB(ARMS, window=4)
    first = SlidingWindowUCB(ARMS, window=4)
    for loss in losses[:5]:
        straight.update(straight.select(), loss)
        first.update(first.select(), loss)
    resumed = SlidingWindowUCB(ARMS, window=4)
    resumed.load_state_dict(json.loads(json.dumps(first.state_dict())))
    for loss in losses[5:]:
        a, b = straight.select(), resumed.select()
        assert a == b and straight.update(a, loss) == resumed.update(b, loss)
    assert straight.state_dict() == resumed.state_dict()


def test_restoring_a_state_with_other_arms_is_rejected():
    state = SlidingWindowUCB(ARMS).state_dict()
    with pytest.raises(ConfigError, match=r"saved RobustVLA bandit has arms \['a', 'b', 'c'\].*robustvla.arms"):
        SlidingWindowUCB(["a", "b"]).load_state_dict(state)
