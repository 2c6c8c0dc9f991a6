"""CareACTConfig: LeRobot's ACTConfig plus the nested ``care`` block, registered as type "act"."""

from dataclasses import dataclass, field

from lerobot.policies.act.configuration_act import ACTConfig

from lerobot_care.care.config import CareConfig
from lerobot_care.care.policy_config import CarePolicyConfigMixin


@dataclass
class CareACTConfig(CarePolicyConfigMixin, ACTConfig):
    care: CareConfig = field(default_factory=CareConfig)

    def _care_incompatibilities(self) -> list[str]:
        if self.temporal_ensemble_coeff is not None:
            return [f"temporal_ensemble_coeff={self.temporal_ensemble_coeff!r} (ACT infers every step then)"]
        return super()._care_incompatibilities()
