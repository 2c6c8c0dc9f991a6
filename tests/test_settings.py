"""Where the protocol's settings differ from LeRobot's defaults to match the paper: X-VLA's control mode
and state space, clean episodes per suite, Meta-World's perturbations, the cost protocol and fixed-H grids."""

import math
from pathlib import Path

import pytest
import torch
import yaml
from lerobot.envs.configs import LiberoEnv, MetaworldEnv

from lerobot_care import perturbations as P
from lerobot_care.care.config import ConfigError
from lerobot_care.evaluation.envs import check_policy_fits_env, state_bounds_for
from lerobot_care.evaluation.protocol import parse_sweep_config
from lerobot_care.registry import care_config_class

try:
    from tests import tiny_policies as tp
except ImportError:  # pragma: no cover - tests/ on sys.path instead
    import tiny_policies as tp

ROOT = Path(__file__).resolve().parents[1]
EVAL = ROOT / "configs" / "eval"
STATE = "observation.state"
LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")


def _runs(prefix: str) -> list[Path]:
    return sorted(EVAL.glob(f"{prefix}_*.yaml"))


# --- X-VLA on LIBERO: control mode -------------------------------------------------------------------


def test_lerobot_xvla_libero_pipeline_emits_absolute_targets_and_libero_defaults_to_relative():
    """The facts the X-VLA protocol files rest on, read off LeRobot 0.6.1 itself."""
    from lerobot.policies.xvla.processor_xvla import (
        XVLARotation6DToAxisAngleProcessorStep,
        make_xvla_libero_pre_post_processors,
    )

    _, post = make_xvla_libero_pre_post_processors()
    assert any(isinstance(s, XVLARotation6DToAxisAngleProcessorStep) for s in post.steps)
    assert LiberoEnv(task="libero_goal").control_mode == "relative"


def test_xvla_protocols_run_libero_in_absolute_control_mode():
    runs = _runs("libero") + [EVAL / "cost" / "libero_xvla.yaml"]
    xvla = [p for p in runs if p.stem.endswith("_xvla")]
    assert len(xvla) == 5  # four suites and the cost protocol
    for path in runs:
        cfg = parse_sweep_config(path, [])
        assert cfg.env.control_mode == ("absolute" if path in xvla else "relative"), path.name


def test_xvla_on_libero_in_relative_mode_is_refused():
    xvla = tp.make_tiny_config("xvla", care_config_class("xvla"))
    with pytest.raises(ConfigError, match="env.control_mode must be 'absolute' for X-VLA on LIBERO.*'relative'"):
        check_policy_fits_env(xvla, LiberoEnv(task="libero_goal"))
    check_policy_fits_env(xvla, LiberoEnv(task="libero_goal", control_mode="absolute"))
    check_policy_fits_env(tp.make_tiny_config("act", care_config_class("act")), LiberoEnv(task="libero_goal"))


# --- X-VLA on LIBERO: the state space of state perturbations ------------------------------------------


def _xvla_observation():
    """An observation after X-VLA's real LeRobot env preprocessor, from a LIBERO-shaped raw one."""
    from lerobot.envs.factory import make_env_pre_post_processors

    xvla = tp.make_tiny_config("xvla", care_config_class("xvla"))
    env = LiberoEnv(task="libero_goal", control_mode="absolute")
    pre, _ = make_env_pre_post_processors(env, xvla)
    b = 3
    pos = torch.tensor([[0.1, 0.2, 0.3], [0.4, -0.5, 0.6], [-0.2, 0.0, 1.1]])
    angle = torch.tensor([0.3, -1.0, 2.0])
    c, s = torch.cos(angle), torch.sin(angle)
    mat = torch.zeros(b, 3, 3)  # rotations about z
    mat[:, 0, 0], mat[:, 0, 1], mat[:, 1, 0], mat[:, 1, 1], mat[:, 2, 2] = c, -s, s, c, 1.0
    raw = {
        "observation.images.image": torch.rand(b, 3, 8, 8),
        "observation.images.image2": torch.rand(b, 3, 8, 8),
        "observation.robot_state": {
            "eef": {"pos": pos, "quat": torch.zeros(b, 4), "mat": mat},
            "gripper": {"qpos": torch.full((b, 2), 0.04), "qvel": torch.zeros(b, 2)},
            "joints": {"pos": torch.zeros(b, 7), "vel": torch.zeros(b, 7)},
        },
    }
    obs = {k: v for k, v in pre(raw).items() if k.startswith("observation.")}
    return obs, pos, mat, state_bounds_for(env, xvla)


def test_xvla_state_layout_matches_lerobots_processor():
    obs, pos, mat, bounds = _xvla_observation()
    state = obs[STATE]
    assert state.shape == (3, P.bounds.XVLA_STATE_DIM) and bounds.dim == state.shape[1]
    torch.testing.assert_close(state[:, P.bounds.XVLA_POSITION], pos)
    torch.testing.assert_close(state[:, P.bounds.XVLA_ROTATION_6D], torch.cat([mat[:, :, 0], mat[:, :, 1]], 1))
    assert not state[:, P.bounds.XVLA_GRIPPER].any()  # LeRobot gives X-VLA no gripper reading
    assert not state[:, P.bounds.XVLA_SECOND_ARM].any()
    # Other policies on LIBERO keep LeRobot's 8-dim state and the paper's fallbacks.
    assert state_bounds_for(LiberoEnv(task="libero_goal")).dim == 8


def test_xvla_state_perturbations_corrupt_position_orientation_and_gripper_only():
    obs, _, _, bounds = _xvla_observation()
    state = obs[STATE]
    gen = torch.Generator().manual_seed(0)
    pose = slice(0, P.bounds.XVLA_GRIPPER + 1)  # position, 6D rotation, gripper slot

    spiked = P.get("state_spike")(obs, generator=gen, bounds=bounds)[STATE]
    assert torch.equal(spiked[:, :3], torch.ones(3, 3))  # LIBERO's eef box is +-inf: the paper's fallback 1
    assert torch.equal(spiked[:, 3:], state[:, 3:])

    big = {**obs, STATE: state.repeat(200, 1)}
    noisy = P.get("random_state")(big, generator=gen, bounds=bounds)[STATE]
    mag = noisy[:, pose].abs()  # b = 1 everywhere: fallback for position and gripper, exact for rot6d
    assert (mag >= 1.0).all() and (mag <= 2.0).all()
    assert ((noisy[:, pose] > 0).any(0) & (noisy[:, pose] < 0).any(0)).all()
    assert not noisy[:, P.bounds.XVLA_SECOND_ARM].any()  # the absent second arm stays zero padding
    assert bounds.source_used_for("random_state") == "mixed"
    assert bounds.source_used_for("state_spike") == "fallback"

    assert not P.get("zero_fill")(obs, generator=gen, bounds=bounds)[STATE].any()


def test_lerobot_care_eval_plans_xvla_state_perturbations_in_xvla_space():
    from types import SimpleNamespace

    from lerobot_care.evaluation.cli_eval import plan_for
    from lerobot_care.perturbations.schedule import PerturbationConfig

    env = LiberoEnv(task="libero_goal", control_mode="absolute")
    for policy_type, source, dim in (("xvla", "xvla-libero-layout", 20), ("act", "env-infinite", 8)):
        policy = tp.make_tiny_config(policy_type, care_config_class(policy_type))
        cfg = SimpleNamespace(perturbation=PerturbationConfig(type="random_state", step=3), policy=policy, env=env)
        plan = plan_for(cfg)
        assert (plan.bounds.source, plan.bounds.dim) == (source, dim)


# --- episodes and perturbations per suite ------------------------------------------------------------


def test_libero_runs_50_clean_episodes_and_metaworld_10():
    for path in _runs("libero"):
        cfg = parse_sweep_config(path, [])
        assert cfg.clean_episodes == 50 and cfg.episodes_per_step == 10, path.name
    for path in _runs("metaworld"):
        cfg = parse_sweep_config(path, [])
        assert cfg.clean_episodes == 10 and cfg.episodes_per_step == 10, path.name
    assert "50 episodes per task" in (EVAL / "suites" / "libero.yaml").read_text()
    assert "10 episodes per task for the clean condition" in (EVAL / "suites" / "metaworld_mt50.yaml").read_text()


def test_metaworld_defaults_to_the_papers_three_perturbations_with_all_eight_as_option(tmp_path):
    for path in _runs("metaworld"):
        assert parse_sweep_config(path, []).perturbations == ["motion_blur", "random_state", "data_loss"]
    for path in _runs("libero"):
        assert parse_sweep_config(path, []).perturbations == P.available()
    run = tmp_path / "all8.yaml"
    run.write_text(yaml.safe_dump({"include": [
        str(EVAL / "metaworld_mt50_pi05.yaml"), str(EVAL / "options" / "all_perturbations.yaml"),
    ]}))
    assert parse_sweep_config(run, []).perturbations == P.available()


def test_cost_protocol_is_clean_five_initial_conditions_one_env():
    paths = sorted((EVAL / "cost").glob("libero_*.yaml"))
    assert {p.stem for p in paths} == {f"libero_{m}" for m in ("pi0", "pi05", "pi0_fast", "smolvla", "xvla")}
    for path in paths:
        cfg = parse_sweep_config(path, ["--policy_path=/ckpt"])
        assert cfg.perturbations == [] and cfg.clean_episodes == 5 and cfg.batch_size == 1, path.name
        assert cfg.env.task.split(",") == list(LIBERO_SUITES) and cfg.policy_device == "cuda"
        assert {"vanilla", "care"} <= set(cfg.methods)


# --- fixed-H methods get their own grid ---------------------------------------------------------------


def test_fixed_h_method_is_swept_on_its_own_inference_steps():
    methods = "--methods={vanilla: [--n_action_steps=15], fixed_h20: [--n_action_steps=20], care: [--care.tau=1.0]}"
    cfg = parse_sweep_config(EVAL / "libero_goal_pi05.yaml", [methods])
    assert cfg.grid_for(61, "fixed_h20") == [0, 20, 40, 60]
    assert cfg.grid_for(61, "vanilla") == [0, 15, 30, 45, 60]
    assert cfg.grid_for(61, "care") == cfg.grid_for(61) == [0, 15, 30, 45, 60]  # vanilla's steps
    assert cfg.fixed_length("fixed_h20") == 20 and cfg.fixed_length("care") is None
    # A CARE method's --n_action_steps does not make it fixed-H.
    both = parse_sweep_config(EVAL / "libero_goal_pi05.yaml", ["--methods={c: [--n_action_steps=20, --care.tau=1.0]}"])
    assert both.grid_for(61, "c") == [0, 15, 30, 45, 60]


def test_explicit_grid_off_a_fixed_h_methods_inference_steps_is_refused():
    methods = "--methods={fixed_h20: [--n_action_steps=20], care: [--care.tau=1.0]}"
    with pytest.raises(ConfigError, match=r"grid step 15 is not an inference step of method 'fixed_h20'.*"
                       r"--n_action_steps=20"):
        parse_sweep_config(EVAL / "libero_goal_pi05.yaml", [methods, "--grid=[0,15,30]"])
    # The file's vanilla (H=15) stays in the protocol, so the grid must hit both methods' inferences.
    cfg = parse_sweep_config(EVAL / "libero_goal_pi05.yaml", [methods, "--grid=[0,60,120]"])
    assert cfg.grid_for(121, "fixed_h20") == cfg.grid_for(121, "care") == [0, 60, 120]


@pytest.mark.parametrize(
    "methods, message",
    [
        ("{care: [--care.tau=-1]}", "methods.care: care.tau must be a finite number > 0, got -1.0"),
        ("{care: [--care.tau=abc]}", "methods.care: care.tau must be a finite number > 0, got 'abc'"),
        ("{care: [--care.tua=1]}", "methods.care: unknown CARE option --policy.care.tua"),
        ("{v: [--n_action_steps=0]}", "methods.v: n_action_steps must be an integer >= 1, got '0'"),
        ("{v: [n_action_steps=3]}",
         "methods.v: a policy flag must look like --<field>=<value>, got 'n_action_steps=3'"),
    ],
)
def test_method_flags_are_checked_at_parse_time(methods, message):
    with pytest.raises(ConfigError) as err:
        parse_sweep_config(EVAL / "libero_goal_pi05.yaml", [f"--methods={methods}"])
    assert str(err.value).startswith(message)


def test_metaworld_env_bounds_unchanged_by_the_policy():
    xvla = tp.make_tiny_config("xvla", care_config_class("xvla"))
    for policy in (None, xvla):
        b = state_bounds_for(MetaworldEnv(), policy)
        assert b.source == "metaworld-hand-space" and math.isclose(float(b.high[1]), 1.025)
