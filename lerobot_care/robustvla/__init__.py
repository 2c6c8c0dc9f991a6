"""RobustVLA (Guo et al., arXiv 2510.00037) as a CARE-paper baseline: adversarial fine-tuning through
LeRobot's own training loop.

``lerobot-train --policy.path=<base> --policy.robustvla.enabled=true ...`` trains with the native
LeRobot loss plus an l_inf PGD image loss, on a batch augmented by a UCB-selected visual arm.

* ``config.py``: ``RobustVLAConfig``, the ``--policy.robustvla.*`` flags.
* ``augment.py``: the eight arms; ``bandit.py``: the sliding-window UCB; ``pgd.py``: the attack;
  ``pixels.py``: raw-pixel <-> model-input maps; ``objective.py``: one update's loss.
* ``mixin.py`` / ``policy_config.py``: what the policy and config subclasses add;
  ``sidecar.py`` / ``hooks.py``: the checkpoint files and how they load.
"""

from .config import DEFAULT_ARMS, PROTOCOL_LORA_RANK, PROTOCOL_UPDATES, RobustVLAConfig
from .hooks import install

__all__ = ["DEFAULT_ARMS", "PROTOCOL_LORA_RANK", "PROTOCOL_UPDATES", "RobustVLAConfig", "install"]

# The CARE config classes import this package, so the checkpoint hook is in place whenever the
# plugin's types are (lerobot_care.install() may call install() again; it is idempotent).
install()
