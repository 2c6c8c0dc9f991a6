"""RobustVLAConfig: the validated hyperparameters of the RobustVLA baseline, nested in a policy config.

Draccus turns every field into a flag: ``--policy.robustvla.enabled=true``,
``--policy.robustvla.epsilon=0.05`` … With ``enabled`` false (the default) training is LeRobot's own.
The defaults are the CARE paper's baseline protocol (appendix "Baseline Implementation") and, where the
paper is silent, the values of the public port HongyouZhou/vla-attacker (``vla-scripts/finetune.py``,
``UCBAugmentationBalancer``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from lerobot_care.care.config import ConfigError
from lerobot_care.robustvla.augment import ARMS

# The reference's seven visual arms, in its order, then its no-augmentation arm (8 choices, as the
# paper says). The order matters: untried arms have an infinite UCB index and ties go to the first.
DEFAULT_ARMS = (
    "light_intensity",  # reference: light_intensity_adjustment
    "light_direction",  # simulate_light_direction
    "shadow",  # add_shadow
    "blur",  # simulate_blur
    "scratch_stain",  # add_scratch_and_stain
    "shift",  # image_shift
    "rotation",  # image_rotation
    "none",  # no_augmentation
)

# Recipe length of the paper's protocol ("we evaluate the checkpoint after 8,000 updates"). It is
# LeRobot's own `--steps`; the plugin cannot change that flag's default, so presets set it.
PROTOCOL_UPDATES = 8000
PROTOCOL_LORA_RANK = 32  # `--peft.r`, paper: "LoRA with rank 32"


def _is_number(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _is_int(x: object) -> bool:
    return isinstance(x, int) and not isinstance(x, bool)


@dataclass
class RobustVLAConfig:
    """Input-robustness objective of RobustVLA: UCB-selected augmentation + l_inf PGD on every camera."""

    enabled: bool = False  # off: the policy's forward is LeRobot's, untouched
    epsilon: float = 8 / 255  # l_inf radius in raw [0, 1] pixels, paper: 8/255
    step_size: float = 2 / 255  # PGD step, paper: 2/255
    steps: int = 3  # PGD steps, paper: three
    arms: list[str] = field(default_factory=lambda: list(DEFAULT_ARMS))  # see augment.ARMS
    ucb_alpha: float = 1.0  # UCB exploration coefficient alpha, paper/reference: 1
    ucb_window: int = 100  # sliding window, in updates, reference: 100
    ema_beta: float = 0.9  # weight of the newest loss in each arm's EMA, reference ucb_ema_decay=0.9
    reward_eps: float = 1e-6  # epsilon of the reward's denominator, reference ucb_epsilon

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, bool):
            raise ConfigError(f"robustvla.enabled must be true or false, got {self.enabled!r}")
        if not _is_number(self.epsilon) or not math.isfinite(self.epsilon) or not 0 < self.epsilon <= 1:
            raise ConfigError(
                f"robustvla.epsilon (l_inf radius in [0, 1] pixels) must lie in (0, 1], got {self.epsilon!r}"
            )
        if not _is_number(self.step_size) or not math.isfinite(self.step_size) or self.step_size <= 0:
            raise ConfigError(f"robustvla.step_size must be a finite number > 0, got {self.step_size!r}")
        if not _is_int(self.steps) or self.steps < 1:
            raise ConfigError(f"robustvla.steps (PGD steps) must be an integer >= 1, got {self.steps!r}")
        if not isinstance(self.arms, (list, tuple)) or not self.arms:
            raise ConfigError(f"robustvla.arms must be a non-empty list of arm names, got {self.arms!r}")
        for arm in self.arms:
            if arm not in ARMS:
                raise ConfigError(f"robustvla.arms has an unknown arm {arm!r}; valid arms: {', '.join(ARMS)}")
        if len(set(self.arms)) != len(self.arms):
            raise ConfigError(f"robustvla.arms must not repeat an arm, got {list(self.arms)!r}")
        self.arms = list(self.arms)
        if not _is_number(self.ucb_alpha) or not math.isfinite(self.ucb_alpha) or self.ucb_alpha < 0:
            raise ConfigError(f"robustvla.ucb_alpha must be a finite number >= 0, got {self.ucb_alpha!r}")
        if not _is_int(self.ucb_window) or self.ucb_window < 1:
            raise ConfigError(f"robustvla.ucb_window must be an integer >= 1, got {self.ucb_window!r}")
        if not _is_number(self.ema_beta) or not 0 < self.ema_beta <= 1:
            raise ConfigError(f"robustvla.ema_beta must lie in (0, 1], got {self.ema_beta!r}")
        if not _is_number(self.reward_eps) or not math.isfinite(self.reward_eps) or self.reward_eps <= 0:
            raise ConfigError(f"robustvla.reward_eps must be a finite number > 0, got {self.reward_eps!r}")

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @staticmethod
    def field_names() -> list[str]:
        return [f.name for f in fields(RobustVLAConfig)]
