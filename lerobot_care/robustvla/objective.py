"""RobustVLAObjective: one training update's loss, native LeRobot loss + adversarial image loss.

Per update (CARE paper, appendix "Baseline Implementation"; order as in the reference port's
``finetune.py``):

1. the bandit picks an arm; the arm augments every camera, in raw [0, 1] pixel space;
2. the native loss L_nat is the policy's own LeRobot loss on that batch (for the ``none`` arm, on the
   batch exactly as LeRobot preprocessed it); the bandit is rewarded from L_nat;
3. three-step l_inf PGD (eps 8/255, step 2/255, uniform init, projected) attacks all cameras of the
   augmented batch, in raw pixel space, against the same native loss;
4. the loss is L_nat + L_adv, with L_adv the native loss on the attacked batch.

State and actions are never touched. Raw pixels come from un-normalizing what ``forward`` received
(``PixelCodec``); perturbed frames are re-normalized the same way before the model sees them.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from torch import Tensor

from lerobot_care.care.config import ConfigError

from .augment import apply_arm
from .bandit import SlidingWindowUCB
from .config import RobustVLAConfig
from .pgd import linf_pgd
from .pixels import ChannelAffine, PixelCodec

NativeForward = Callable[[dict[str, Any]], tuple[Tensor, dict | None]]


class RobustVLAObjective:
    """The bandit plus the recipe. Plain data only (no reference to the policy), so it deep-copies and
    pickles with the config that carries it for saving.

    ``normalization_mapping``, ``stats`` and ``before_normalizer`` describe the policy preprocessor's
    camera maps (see ``PixelCodec.for_policy``); the codec is built on first use, because only training
    needs the stats.
    """

    def __init__(
        self,
        config: RobustVLAConfig,
        camera_keys: list[str],
        *,
        normalization_mapping: dict,
        stats: dict | None = None,
        before_normalizer: ChannelAffine | None = None,
    ):
        if not camera_keys:
            raise ConfigError("robustvla.enabled=True needs at least one camera stream; the policy has none")
        self.config = config
        self.camera_keys = list(camera_keys)
        self.bandit = SlidingWindowUCB(
            config.arms,
            alpha=config.ucb_alpha,
            window=config.ucb_window,
            ema_beta=config.ema_beta,
            eps=config.reward_eps,
        )
        self._codec_args = (dict(normalization_mapping), stats, before_normalizer)
        self._codec: PixelCodec | None = None

    @property
    def codec(self) -> PixelCodec:
        if self._codec is None:
            self._codec = PixelCodec.for_policy(self.camera_keys, *self._codec_args)
        return self._codec

    def state_dict(self) -> dict:
        return {"bandit": self.bandit.state_dict()}

    def load_state_dict(self, state: dict) -> None:
        self.bandit.load_state_dict(state["bandit"])

    def __call__(self, forward: NativeForward, batch: dict[str, Any]) -> tuple[Tensor, dict]:
        cfg = self.config
        keys = [k for k in self.camera_keys if k in batch]
        if not keys:
            raise ValueError(f"RobustVLA found none of the policy's cameras {self.camera_keys} in the batch")
        arm = self.bandit.select()
        name = cfg.arms[arm]
        codec = self.codec

        def with_images(raw: dict[str, Tensor]) -> dict[str, Any]:
            out = dict(batch)
            out.update({k: codec.to_model(k, v).to(batch[k].dtype) for k, v in raw.items()})
            return out

        with torch.no_grad():
            raw = {k: codec.to_raw(k, batch[k].detach()).float() for k in keys}
            augmented = {k: apply_arm(name, v) for k, v in raw.items()}
        native_loss, info = forward(batch if name == "none" else with_images(augmented))
        reward = self.bandit.update(arm, float(native_loss.detach().float().mean()))

        adversarial = linf_pgd(
            lambda imgs: forward(with_images(imgs))[0],
            augmented,
            epsilon=cfg.epsilon,
            step_size=cfg.step_size,
            steps=cfg.steps,
        )
        adv_loss, _ = forward(with_images(adversarial))

        info = dict(info or {})
        info.update(
            robustvla_native_loss=float(native_loss.detach().float().mean()),
            robustvla_adv_loss=float(adv_loss.detach().float().mean()),
            robustvla_reward=reward,
        )
        return native_loss + adv_loss, info
