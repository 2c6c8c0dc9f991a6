"""What a perturbation's duration counts: env steps (default, the paper's multi-step protocol) or
inference calls; hand-computed hit steps, the config checks, and the value reaching the fingerprint."""

import draccus
import pytest
import torch
from test_policy_care import _make, _observations

import lerobot_care  # noqa: F401
from lerobot_care.care.config import ConfigError
from lerobot_care.evaluation.fingerprint import NOT_IN_FINGERPRINT
from lerobot_care.evaluation.perturbing import PerturbationPlan, PerturbedEnvProcessor
from lerobot_care.evaluation.protocol import SweepConfig
from lerobot_care.perturbations import get
from lerobot_care.perturbations.schedule import EnvSchedule, ObservationCorruptor, PerturbationConfig

INFERENCES = {0, 1, 16, 31, 46, 61}  # e.g. CARE: H = 1 at the cold start, then 15, 15, ...


def _hits(armed, duration, unit, inference_steps=INFERENCES, horizon=80):
    s = EnvSchedule(armed, duration, duration_unit=unit)
    fired = [t for t in range(horizon) if s.fires(t, t in inference_steps)]
    assert fired == s.hit_steps
    return fired


def test_env_steps_corrupt_the_inferences_inside_d_env_steps_from_the_first_hit():
    assert _hits(0, 5, "env_steps") == [0, 1]  # calls during env steps [0, 5)
    assert _hits(0, 17, "env_steps") == [0, 1, 16]  # [0, 17)
    assert _hits(2, 5, "env_steps") == [16]  # s = 16: [16, 21)
    assert _hits(2, 16, "env_steps") == [16, 31]  # [16, 32)


def test_inferences_corrupt_the_next_d_calls_wherever_they_are():
    assert _hits(0, 5, "inferences") == [0, 1, 16, 31, 46]
    assert _hits(2, 3, "inferences") == [16, 31, 46]
    assert _hits(47, 5, "inferences") == [61]  # the episode ran out of inferences


def test_one_step_is_the_same_single_inference_in_both_units():
    for armed in (0, 1, 2, 30, 61, 62):
        assert _hits(armed, 1, "env_steps") == _hits(armed, 1, "inferences") == [t for t in sorted(INFERENCES)
                                                                                 if t >= armed][:1]


def test_default_unit_is_env_steps_everywhere():
    assert EnvSchedule(0).duration_unit == "env_steps"
    assert PerturbationConfig().duration_unit == "env_steps"
    assert PerturbationPlan(get("zero_fill"), 0).duration_unit == "env_steps"
    assert ObservationCorruptor(get("zero_fill"), [0]).schedules[0].duration_unit == "env_steps"


def test_the_plan_hands_its_unit_to_every_env_schedule():
    corr = PerturbationPlan(get("zero_fill"), [0, 2], duration=3, duration_unit="inferences").corruptor(2)
    assert [s.duration_unit for s in corr.schedules] == ["inferences", "inferences"]
    infer_at = [0, 1, 16, 31, 46]
    zeroed = {0: [], 1: []}
    for step in range(50):
        obs = {"observation.state": torch.ones(2, 4)}
        will = torch.tensor([step in infer_at] * 2)
        out = corr(obs, will)
        for env in range(2):
            if bool((out["observation.state"][env] == 0).all()):
                zeroed[env].append(step)
    assert zeroed == {0: [0, 1, 16], 1: [16, 31, 46]}
    assert corr.hit_steps == [0, 16]


def _drive_fixed_h5(unit, duration, armed, n_steps=30):
    """A real ACT at fixed H = 5 (infers at 0, 5, 10, ...), in the rollout loop's order."""
    policy = _make("act", n_action_steps=5)
    corr = ObservationCorruptor(get("zero_fill"), armed, duration=duration, duration_unit=unit)
    proc = PerturbedEnvProcessor(lambda o: o, corr, policy)
    policy.reset()
    for obs in _observations(n_steps, len(armed), seed=3):
        policy.select_action(proc(obs))
    return [s.hit_steps for s in corr.schedules]


def test_units_under_a_real_fixed_h_policy():
    # d = 5 env steps never reaches the next inference of H = 5; 3 inferences span 15 env steps.
    assert _drive_fixed_h5("env_steps", 5, [3, 11]) == [[5], [15]]
    assert _drive_fixed_h5("inferences", 3, [3, 11]) == [[5, 10, 15], [15, 20, 25]]


@pytest.mark.parametrize(
    "build, message",
    [
        (lambda: PerturbationConfig(type="blackout", duration_unit="steps"),
         "perturbation.duration_unit must be one of env_steps, inferences, got 'steps'"),
        (lambda: EnvSchedule(0, 5, duration_unit="steps"), "duration_unit must be one of env_steps, inferences, got 'steps'"),
        (lambda: ObservationCorruptor(get("zero_fill"), [0], duration_unit="calls"),
         "duration_unit must be one of env_steps, inferences, got 'calls'"),
        (lambda: PerturbationPlan(get("zero_fill"), 0, duration_unit=None).corruptor(1),
         "duration_unit must be one of env_steps, inferences, got None"),
    ],
)
def test_bad_units_are_named(build, message):
    with pytest.raises(ConfigError) as err:
        build()
    assert str(err.value) == message


def _sweep(**over):
    from lerobot_care.envs.metaworld import CareMetaworldEnvConfig

    return SweepConfig(env=CareMetaworldEnvConfig(task="push-v3"), perturbations=["data_loss"], **over)


def test_sweep_config_checks_the_unit():
    with pytest.raises(ConfigError) as err:
        _sweep(duration_unit="steps")
    assert str(err.value) == "duration_unit must be one of env_steps, inferences, got 'steps'"
    with pytest.raises(ConfigError, match=r"perturbation.duration_unit must be one of env_steps, inferences"):
        PerturbationConfig(type="blackout", duration_unit="inference")
    assert _sweep(duration_unit="inferences", duration=5).duration_unit == "inferences"


def test_the_eval_plan_carries_the_unit_and_the_sweep_passes_it():
    """lerobot-care-eval's plan (cli_eval.plan_for) and the sweep's batch plan pass the unit on."""
    import inspect
    from types import SimpleNamespace

    from lerobot.policies.factory import make_policy_config

    from lerobot_care.envs.metaworld import CareMetaworldEnvConfig
    from lerobot_care.evaluation import cli_eval, runner

    cfg = SimpleNamespace(
        perturbation=PerturbationConfig(type="data_loss", step=3, duration=5, duration_unit="inferences"),
        policy=make_policy_config("act", device="cpu"), env=CareMetaworldEnvConfig(task="push-v3"),
    )
    plan = cli_eval.plan_for(cfg)
    assert (plan.duration, plan.duration_unit) == (5, "inferences")
    corruptor = plan.corruptor(2)
    assert all(s.duration_unit == "inferences" for s in corruptor.schedules)
    # The sweep builds its plan inside a rollout batch; its call site must pass the protocol's unit.
    assert "duration_unit=cfg.duration_unit" in inspect.getsource(runner.UnitWorker._plan)


def test_unit_is_part_of_the_fingerprinted_protocol(monkeypatch):
    assert "duration_unit" not in NOT_IN_FINGERPRINT and "duration" not in NOT_IN_FINGERPRINT
    assert draccus.encode(_sweep())["duration_unit"] == "env_steps"
    encoded = draccus.encode(_sweep(duration=5, duration_unit="inferences"))
    assert (encoded["duration"], encoded["duration_unit"]) == (5, "inferences")
    assert PerturbationConfig(type="blackout", duration_unit="inferences").duration_unit == "inferences"
