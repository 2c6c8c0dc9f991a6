"""When perturbations fire: the schedule alone, and driving real ACT policies (fixed H and CARE)."""

import pytest
import torch
from test_policy_care import _make, _observations

import lerobot_care  # noqa: F401
from lerobot_care.care.config import CareConfig
from lerobot_care.evaluation.perturbing import PerturbationPlan, PerturbedEnvProcessor, annotate_perturbation
from lerobot_care.perturbations import get
from lerobot_care.perturbations.schedule import EnvSchedule, ObservationCorruptor, PerturbationConfig


def _fire_steps(armed, duration, inference_steps, horizon=40):
    s = EnvSchedule(armed, duration)
    return [t for t in range(horizon) if s.fires(t, t in inference_steps)]


def test_fixed_h_hits_exactly_the_first_inference_at_or_after_t():
    assert _fire_steps(5, 1, {0, 4, 8, 12, 16}) == [8]
    assert _fire_steps(8, 1, {0, 4, 8, 12, 16}) == [8]
    assert _fire_steps(0, 1, {0, 4, 8}) == [0]


def test_adaptive_inference_steps_and_duration():
    care_steps = {0, 1, 6, 7, 13, 20}
    assert _fire_steps(5, 1, care_steps) == [6]
    assert _fire_steps(5, 3, care_steps) == [6, 7]  # inference calls during [6, 9)
    assert _fire_steps(5, 8, care_steps) == [6, 7, 13]  # [6, 14)
    assert _fire_steps(21, 1, care_steps) == []  # the episode had no inference after t
    assert _fire_steps(None, 1, care_steps) == []


def test_corruptor_rows_have_their_own_armed_steps_and_input_is_untouched():
    corr = ObservationCorruptor(get("zero_fill"), [0, 2, None], duration=1)
    infer_at = {0: [1, 1, 1], 1: [0, 0, 0], 2: [1, 1, 1], 3: [1, 1, 1]}
    for step in range(4):
        obs = {"observation.state": torch.ones(3, 4) * (step + 1), "task": ["a", "b", "c"]}
        out = corr(obs, torch.tensor(infer_at[step], dtype=torch.bool))
        assert torch.all(obs["observation.state"] == step + 1)  # never mutated
        zeroed = [bool((out["observation.state"][i] == 0).all()) for i in range(3)]
        assert zeroed == [step == 0, step == 2, False], step
        assert out["task"] is obs["task"]
    assert corr.hit_steps == [0, 2, None] and corr.armed_steps == [0, 2, None]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(type="nope"), "perturbation.type='nope' is unknown"),
        (dict(type="blackout", duration=0), "perturbation.duration must be an integer >= 1, got 0"),
        (dict(type="blackout", step=-3), "perturbation.step must be an integer >= 0, got -3"),
    ],
)
def test_bad_perturbation_config(kwargs, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        PerturbationConfig(**kwargs)


def _drive(policy, armed, duration=1, n_steps=40, batch=3):
    """The rollout loop's order: env preprocessor (+ corruption) -> policy.select_action."""
    corr = ObservationCorruptor(get("zero_fill"), armed, duration=duration)
    proc = PerturbedEnvProcessor(lambda o: o, corr, policy)
    policy.reset()
    consumed_corrupt = []  # (step, env) pairs where an inference consumed a zeroed state
    for step, obs in enumerate(_observations(n_steps, batch, seed=3)):
        will = policy.care_will_infer(batch).clone()
        seen = proc(obs)
        for env in range(batch):
            if bool((seen["observation.state"][env] == 0).all()):
                assert will[env], "an observation no inference consumes was corrupted"
                consumed_corrupt.append((step, env))
        policy.select_action(seen)
    return corr, consumed_corrupt


@pytest.mark.parametrize("care", [None, CareConfig(tau=0.5, max_length=6)], ids=["fixed_h", "care"])
def test_exactly_one_inference_is_corrupted_per_env(care):
    policy = _make("act", care=care) if care else _make("act", n_action_steps=5)
    armed = [3, 11, 22]
    corr, consumed = _drive(policy, armed)
    assert sorted(env for _, env in consumed) == [0, 1, 2]
    for env, t in enumerate(armed):
        (hit,) = [s for s, e in consumed if e == env]
        assert hit >= t and corr.hit_steps[env] == hit
    summaries = annotate_perturbation(policy.care_episode_summaries([40] * 3), corr, PerturbationPlan(get("zero_fill"), armed))
    for env, ep in enumerate(summaries):
        assert ep["hit_step"] == corr.hit_steps[env] and ep["hit_step"] in ep["inference_steps"]
        assert len(ep["perturbed_lengths"]) == 1
    if care is None:  # fixed H = 5: the first inference step >= t
        assert corr.hit_steps == [5, 15, 25]


def test_duration_corrupts_every_inference_in_the_window_under_care():
    policy = _make("act", care=CareConfig(tau=0.05, max_length=6))  # tau tiny -> H = 1: infers every step
    corr, consumed = _drive(policy, [4, 4, 4], duration=3, n_steps=20)
    assert sorted(consumed) == [(s, e) for s in (4, 5, 6) for e in range(3)]


def test_packet_loss_copies_from_the_previous_clean_frame_of_the_same_env():
    corr = ObservationCorruptor(get("packet_loss", n_blocks=0), [1, None], duration=1)
    frames = [torch.full((2, 3, 32, 200), v) for v in (0.25, 0.75)]
    corr({"observation.images.image": frames[0]}, torch.tensor([True, True]))
    out = corr({"observation.images.image": frames[1]}, torch.tensor([True, True]))["observation.images.image"]
    changed = out[0] != 0.75
    assert changed.any() and torch.all(out[0][changed] == 0.25)  # stale regions come from step 0
    assert torch.all(out[1] == 0.75)  # env 1 is not armed
