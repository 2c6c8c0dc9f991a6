"""Tiny, fully offline, *real* LeRobot 0.6.1 policies for tests.

Everything here builds the genuine LeRobot classes (``PI0Policy``, ``PI05Policy``,
``PI0FastPolicy``, ``SmolVLAPolicy``, ``XVLAPolicy``, ``ACTPolicy``, ``DiffusionPolicy``)
with tiny random weights, and LeRobot's real pre/post-processors from
``lerobot.policies.factory.make_pre_post_processors``.  Nothing is fetched from the
Hugging Face Hub: every tokenizer / processor / backbone config the policies need is
built locally (in a per-process temporary directory) and the config fields that name
them are pointed at those local directories.

Public API
----------
``make_tiny_config(policy_type, config_cls=None, *, cameras=1, **overrides)``
``make_tiny_policy(policy_type, config_cls=None, policy_cls=None, seed=0, **overrides)``
    -> ``(policy, preprocessor, postprocessor)``
``make_tiny_batch(config, batch_size, seed=0, task="pick up the cube")``
``make_tiny_dataset_stats(config)``
``predict_action_chunk_online(policy, preprocessed_batch, **kw)``  (select_action-style call;
    needed for diffusion, see its docstring)
``tiny_construction_env(policy_type, config)``  (wrap ``from_pretrained`` of a saved tiny policy)
``shrink_pi_models(vocab_size=...)``  (context manager, see below)
``offline_hub_redirects(tokenizers=..., processors=...)``  (context manager, see below)
``vanilla_config_cls / vanilla_policy_cls / vanilla_processor_factory(policy_type)``
    (stock LeRobot classes, resolved by import path, *not* via the registry, which
    ``lerobot_care.registry.install()`` re-points at the CARE subclasses)

Substitutions (all documented where they happen)
-----------------------------------------------
* Text tokenizers (PaliGemma for pi0/pi05/pi0_fast, SmolVLM for smolvla, BART for xvla)
  are replaced by a tiny word-level ``tokenizers`` tokenizer saved with
  ``save_pretrained`` and loaded back through the normal ``AutoTokenizer`` code path.
  For the PaliGemma stand-in the vocabulary layout mimics the real one as far as
  pi0_fast relies on it: ``[regular tokens][FAST action-token region][fast_skip_tokens
  reserved tokens]`` so that ``vocab_size - 1 - fast_skip_tokens - t`` (pi0_fast's
  action-token <-> PaliGemma-token mapping) lands inside the vocabulary.
* The FAST action tokenizer (Hub: ``lerobot/fast-action-tokenizer`` / ``physical-intelligence/fast``,
  remote-code ``UniversalActionProcessor``) is replaced by the *port of the same class that
  ships inside lerobot itself*
  (``lerobot.policies.molmoact2.molmoact2_hf_model.action_tokenizer.UniversalActionProcessor``:
  same ``__call__`` (DCT -> round -> chr -> BPE), ``bpe_tokenizer``, ``min_token``, ``scale``
  and ``fit`` as the Hub file), fitted locally with its own ``fit()`` on random smooth action
  chunks (BPE vocab ~256).
* pi0 / pi05 hard-code ``tokenizer_name="google/paligemma-3b-pt-224"`` in their processor
  factories and pi0_fast loads the FAST tokenizer with ``AutoProcessor.from_pretrained(...,
  trust_remote_code=True)``; those two lookups are redirected to the local objects by
  ``offline_hub_redirects`` (a patch of ``AutoTokenizer.from_pretrained`` /
  ``AutoProcessor.from_pretrained`` that only rewrites the listed names and forwards
  everything else unchanged).  The redirect is only active while the policy and its
  processors are constructed (the only time these are called).
* pi0 / pi05 / pi0_fast have no "small" configuration (Gemma sizes come from the variant
  names, SigLIP / projection sizes are hard-coded in ``PaliGemmaWithExpertModel.__init__``
  / ``PI0FastPaliGemma.__init__``), so ``shrink_pi_models`` patches, *only during
  construction*, the three module-level names those ``__init__`` methods look up:
  ``get_gemma_config`` and the two HF model classes.  All modelling code that runs at
  inference time (PaliGemmaWithExpertModel.forward, PI0Pytorch.sample_actions /
  denoise_step, PI0FastPytorch.sample_actions_fast_kv_cache, detokenization, ...) is the
  unmodified LeRobot code.

Everything is float32 on CPU.
"""

from __future__ import annotations

import atexit
import contextlib
import functools
import importlib
import logging
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any
from unittest import mock

# Belt and braces: nothing in here may touch the Hub (only effective if huggingface_hub is
# not imported yet; the test command also sets it).
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from lerobot.configs import FeatureType, PolicyFeature, PreTrainedConfig  # noqa: E402
from lerobot.utils.constants import ACTION, OBS_IMAGES, OBS_STATE  # noqa: E402

logger = logging.getLogger(__name__)

SUPPORTED_POLICY_TYPES: tuple[str, ...] = ("pi0", "pi05", "pi0_fast", "smolvla", "xvla", "act", "diffusion")

STATE_DIM = 8
ACTION_DIM = 7
IMAGE_SHAPE = (3, 32, 32)  # (C, H, W) of the raw camera frames handed to the preprocessor
CHUNK_SIZE = 8  # actions predicted per model call (diffusion: `horizon`)
N_ACTION_STEPS = 4  # deliberately < CHUNK_SIZE so chunk-vs-n_action_steps semantics are visible

# Hub ids that LeRobot hard-codes (not reachable via config fields).
PALIGEMMA_TOKENIZER_HUB_ID = "google/paligemma-3b-pt-224"

# The PaliGemma / SigLIP / Gemma numbers used by `shrink_pi_models`.
# Gemma: both the VLM and the action expert must share num_heads / num_kv_heads / head_dim /
# depth (PaliGemmaWithExpertModel concatenates their q/k/v along the sequence axis and zips
# their layers with strict=True), and `compute_layer_complete` (training forward of pi0/pi05)
# hard-codes `1 * 8 * head_dim`, so num_heads must stay 8.
TINY_GEMMA = {
    "gemma_2b": dict(width=32, depth=2, mlp_dim=64, num_heads=8, num_kv_heads=1, head_dim=8),  # VLM
    "gemma_300m": dict(width=16, depth=2, mlp_dim=32, num_heads=8, num_kv_heads=1, head_dim=8),  # expert
}
TINY_SIGLIP = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2)
TINY_SIGLIP_TOKENS_PER_SIDE = 4  # patch_size = image_size // 4  ->  16 image tokens per camera

_TASK_WORDS = ["task", "state", "action", "pick", "up", "put", "place", "push", "pull", "lift", "open", "close", "move", "grasp", "release", "insert", "stack", "turn", "slide", "the", "a", "an", "and", "on", "in", "into", "onto", "to", "of", "from", "with", "at", "it", "its", "this", "that", "left", "right", "top", "bottom", "front", "back", "red", "blue", "green", "yellow", "black", "white", "cube", "block", "bowl", "plate", "cup", "mug", "drawer", "door", "box", "bin", "object", "objects", "table", "robot", "arm", "gripper", "handle", "button", "lid"]


# --------------------------------------------------------------------------------------
# Temporary asset directory
# --------------------------------------------------------------------------------------
@functools.cache
def _asset_root() -> Path:
    root = Path(tempfile.mkdtemp(prefix="lerobot_care_tiny_assets_"))
    atexit.register(shutil.rmtree, root, ignore_errors=True)
    return root


def _asset_dir(name: str) -> Path:
    d = _asset_root() / name
    d.mkdir(parents=True, exist_ok=True)
    return d


# --------------------------------------------------------------------------------------
# Tiny text tokenizers
# --------------------------------------------------------------------------------------
def _build_word_level_tokenizer(
    *,
    extra_special: dict[str, str] | None = None,
    n_action_region: int = 0,
    n_reserved_tail: int = 0,
):
    """A tiny word-level fast tokenizer (no Hub).

    Vocabulary: ``<pad> <eos> <bos> <unk>`` + model specific special tokens + punctuation +
    the integers 0..255 (pi05 / pi0_fast put the 256-bin discretized state in the prompt) +
    a small English task vocabulary (lower and Capitalized), then ``n_action_region`` tokens
    ``<act_i>`` and ``n_reserved_tail`` tokens ``<reserved_i>`` at the very end.
    Unknown words map to ``<unk>``.
    """
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    extra_special = dict(extra_special or {})
    words: list[str] = ["<pad>", "<eos>", "<bos>", "<unk>", *extra_special.values()]
    words += list(":;,.|!?-_'\"()[]{}/+*=#")
    words += [str(i) for i in range(256)]
    words += ["Task", "State", "Action"]
    words += _TASK_WORDS + [w.capitalize() for w in _TASK_WORDS]
    vocab = {w: i for i, w in enumerate(dict.fromkeys(words))}
    n_regular = len(vocab)
    # pi0_fast maps FAST action token `t` to PaliGemma id `vocab_size - 1 - fast_skip_tokens - t`,
    # i.e. the region just below the reserved tail, counted downwards.
    for t in reversed(range(n_action_region)):
        vocab[f"<act_{t}>"] = len(vocab)
    for i in range(n_reserved_tail):
        vocab[f"<reserved_{i}>"] = len(vocab)

    backend = Tokenizer(models.WordLevel(vocab=vocab, unk_token="<unk>"))
    backend.pre_tokenizer = pre_tokenizers.Whitespace()
    backend.decoder = decoders.WordPiece(prefix="##", cleanup=False)
    tok = PreTrainedTokenizerFast(
        tokenizer_object=backend,
        bos_token="<bos>",
        eos_token="<eos>",
        pad_token="<pad>",
        unk_token="<unk>",
        extra_special_tokens=extra_special or None,
        clean_up_tokenization_spaces=False,
    )
    return tok, n_regular


@functools.cache
def tiny_paligemma_tokenizer_dir(n_fast_tokens: int = 0, fast_skip_tokens: int = 128) -> str:
    """Local stand-in for ``google/paligemma-3b-pt-224``'s tokenizer (see module docstring)."""
    d = _asset_dir(f"paligemma_tokenizer_f{n_fast_tokens}_s{fast_skip_tokens}")
    tok, _ = _build_word_level_tokenizer(n_action_region=n_fast_tokens, n_reserved_tail=fast_skip_tokens)
    tok.save_pretrained(d)
    return str(d)


@functools.cache
def tiny_text_tokenizer_dir() -> str:
    """Generic tiny tokenizer (used as the local stand-in for xvla's ``facebook/bart-large``)."""
    d = _asset_dir("text_tokenizer")
    tok, _ = _build_word_level_tokenizer()
    tok.save_pretrained(d)
    return str(d)


def _load_tokenizer(path: str, **kwargs):
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(path, **kwargs)


# --------------------------------------------------------------------------------------
# Tiny FAST action tokenizer (pi0_fast)
# --------------------------------------------------------------------------------------
def _fast_processor_cls():
    # The FAST processor code is not on PyPI; lerobot ships a port of the Hub's
    # `processing_action_tokenizer.UniversalActionProcessor` for molmoact2. Same encode /
    # decode maths and the `bpe_tokenizer` / `min_token` / `scale` attributes pi0_fast uses.
    from lerobot.policies.molmoact2.molmoact2_hf_model.action_tokenizer import UniversalActionProcessor

    return UniversalActionProcessor


@functools.cache
def tiny_fast_tokenizer_dir(time_horizon: int = N_ACTION_STEPS, action_dim: int = ACTION_DIM) -> str:
    """Fit a small FAST (DCT + BPE) tokenizer on random smooth, normalized action chunks."""
    cls = _fast_processor_cls()
    rng = np.random.default_rng(1234)
    chunks = []
    for _ in range(256):
        # smooth-ish random trajectories in the (MEAN_STD-)normalized range
        start, end = rng.normal(size=(2, action_dim)) * 0.8
        w = np.linspace(0.0, 1.0, time_horizon)[:, None]
        chunks.append(np.clip(start * (1 - w) + end * w + 0.05 * rng.normal(size=(time_horizon, action_dim)), -3, 3))
    proc = cls.fit(chunks, scale=10, vocab_size=256, time_horizon=time_horizon, action_dim=action_dim)
    d = _asset_dir(f"fast_tokenizer_h{time_horizon}_a{action_dim}")
    proc.save_pretrained(d)
    return str(d)


@functools.cache
def _fast_vocab_size(path: str) -> int:
    from transformers import PreTrainedTokenizerFast

    return len(PreTrainedTokenizerFast.from_pretrained(path))


def load_tiny_fast_processor(path: str):
    """Load the locally fitted FAST processor (lerobot's own local loader for that class)."""
    return _fast_processor_cls().from_pretrained_local(path)


# --------------------------------------------------------------------------------------
# Tiny SmolVLM (smolvla)
# --------------------------------------------------------------------------------------
@functools.cache
def tiny_smolvlm_dir(image_size: int = 32) -> str:
    """A local dir usable as ``SmolVLAConfig.vlm_model_name`` with ``load_vlm_weights=False``.

    Contains a tiny ``SmolVLMConfig`` (config.json; SmolVLA then builds
    ``SmolVLMForConditionalGeneration(config)`` with random weights) and a
    ``SmolVLMProcessor`` (tiny tokenizer with SmolVLM's special image tokens, which
    SmolVLA reads as ``processor.tokenizer.fake_image_token_id`` / ``global_image_token_id``).
    """
    from transformers import SmolVLMConfig, SmolVLMImageProcessor, SmolVLMProcessor
    from transformers.models.smolvlm.video_processing_smolvlm import SmolVLMVideoProcessor

    d = _asset_dir(f"smolvlm_{image_size}")
    tok, _ = _build_word_level_tokenizer(
        extra_special={
            "fake_image_token": "<fake_token_around_image>",
            "image_token": "<image>",
            "global_image_token": "<global-img>",
            "end_of_utterance_token": "<end_of_utterance>",
        }
    )
    patch = image_size // 4
    image_seq_len = (image_size // patch) ** 2 // 4  # scale_factor=2 pixel shuffle
    proc = SmolVLMProcessor(
        image_processor=SmolVLMImageProcessor(
            do_image_splitting=False,
            size={"longest_edge": image_size},
            max_image_size={"longest_edge": image_size},
        ),
        tokenizer=tok,
        video_processor=SmolVLMVideoProcessor(),
        image_seq_len=image_seq_len,
    )
    proc.save_pretrained(d)
    cfg = SmolVLMConfig(
        vision_config=dict(
            hidden_size=32,
            intermediate_size=64,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=image_size,
            patch_size=patch,
        ),
        text_config=dict(
            model_type="llama",
            hidden_size=32,
            intermediate_size=64,
            num_hidden_layers=2,
            num_attention_heads=4,
            num_key_value_heads=2,
            head_dim=8,
            vocab_size=len(tok),
            max_position_embeddings=512,
            pad_token_id=tok.pad_token_id,
            rms_norm_eps=1e-5,
        ),
        scale_factor=2,
        image_token_id=tok.convert_tokens_to_ids("<image>"),
        pad_token_id=tok.pad_token_id,
    )
    cfg.save_pretrained(d)
    return str(d)


# --------------------------------------------------------------------------------------
# Tiny Florence-2 (xvla)
# --------------------------------------------------------------------------------------
def tiny_florence_config(vocab_size: int, d_model: int = 32) -> dict[str, Any]:
    """Native-format Florence2 config dict for ``XVLAConfig.florence_config`` (2-stage DaViT + 1+1 layer BART)."""
    return {
        "vision_config": {
            "model_type": "florence_vision",
            "depths": [1, 1],
            "patch_size": [7, 3],
            "patch_stride": [4, 2],
            "patch_padding": [3, 1],
            "patch_prenorm": [False, True],
            "embed_dim": [16, 32],
            "num_heads": [1, 2],
            "num_groups": [1, 2],
            "window_size": 2,
            "drop_path_rate": 0.0,
            "projection_dim": d_model,
            "max_position_embeddings": 16,
            "max_temporal_embeddings": 4,
        },
        "text_config": {
            "model_type": "bart",
            "vocab_size": vocab_size,
            "d_model": d_model,
            "encoder_layers": 1,
            "decoder_layers": 1,
            "encoder_attention_heads": 2,
            "decoder_attention_heads": 2,
            "encoder_ffn_dim": 64,
            "decoder_ffn_dim": 64,
            "max_position_embeddings": 128,
            "pad_token_id": 0,
            "bos_token_id": 2,
            "eos_token_id": 1,
            "decoder_start_token_id": 1,
            "forced_eos_token_id": 1,
        },
        "pad_token_id": 0,
        "bos_token_id": 2,
        "eos_token_id": 1,
        "image_token_id": vocab_size - 1,
    }


# --------------------------------------------------------------------------------------
# Hub redirects
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def offline_hub_redirects(
    tokenizers: dict[str, str] | None = None,
    processors: dict[str, Any] | None = None,
) -> Iterator[None]:
    """Redirect specific Hub ids to local assets while active.

    ``tokenizers``: ``{hub_id: local_dir}`` -> ``AutoTokenizer.from_pretrained(hub_id, **kw)``
    becomes ``AutoTokenizer.from_pretrained(local_dir, **kw)`` (same kwargs, real loader).
    ``processors``: ``{name: zero-arg factory}`` -> ``AutoProcessor.from_pretrained(name, ...)``
    returns ``factory()``. Any other name is forwarded unchanged to the real loader (and will
    therefore fail offline, which is what we want to notice).
    """
    from transformers import AutoProcessor, AutoTokenizer

    tokenizers = dict(tokenizers or {})
    processors = dict(processors or {})
    orig_tok = AutoTokenizer.from_pretrained
    orig_proc = AutoProcessor.from_pretrained

    def tok_from_pretrained(name, *args, **kwargs):
        return orig_tok(tokenizers.get(str(name), name), *args, **kwargs)

    def proc_from_pretrained(name, *args, **kwargs):
        if str(name) in processors:
            return processors[str(name)]()
        return orig_proc(name, *args, **kwargs)

    with (
        mock.patch.object(AutoTokenizer, "from_pretrained", tok_from_pretrained),
        mock.patch.object(AutoProcessor, "from_pretrained", proc_from_pretrained),
    ):
        yield


# --------------------------------------------------------------------------------------
# Shrinking pi0 / pi05 / pi0_fast
# --------------------------------------------------------------------------------------
_PI_MODELING_MODULES = (
    "lerobot.policies.pi0.modeling_pi0",
    "lerobot.policies.pi05.modeling_pi05",
    "lerobot.policies.pi0_fast.modeling_pi0_fast",
)


@contextlib.contextmanager
def shrink_pi_models(
    vocab_size: int | None = None,
    gemma: dict[str, dict[str, int]] | None = None,
    siglip: dict[str, int] | None = None,
) -> Iterator[None]:
    """Make ``PI0Policy`` / ``PI05Policy`` / ``PI0FastPolicy`` construct tiny backbones.

    While active, in each of ``modeling_pi0``, ``modeling_pi05`` and ``modeling_pi0_fast``:

    1. ``get_gemma_config(variant)`` returns the module's own ``GemmaConfig`` with the
       ``TINY_GEMMA[variant]`` numbers instead of 2B / 300M (width, depth, mlp_dim, heads).
       This feeds both the PaliGemma text tower and the action expert, *and* the
       policy-level projections (``action_in_proj``, ``state_proj``, ``time_mlp_*`` are sized
       from ``action_expert_config.width``).
    2. ``PaliGemmaForConditionalGenerationWithPiGemma(config=...)`` receives the
       ``PaliGemmaConfig`` that the LeRobot ``__init__`` assembled and, before calling the real
       class, overrides what LeRobot hard-codes there:
         - vision tower (SigLIP so400m defaults + ``intermediate_size=4304``) -> ``TINY_SIGLIP``,
           ``patch_size = image_size // 4`` (16 tokens per camera; ``image_size`` is what LeRobot
           set: ``config.image_resolution`` for pi0/pi05, the 224 default for pi0_fast);
         - ``vision_config.projection_dim = 2048`` -> the tiny text width (the projector output
           must equal the Gemma width, which is what 2048 encodes for gemma_2b);
         - ``vocab_size = 257152`` (text vocab, lm_head) -> ``vocab_size`` if given (the tiny
           tokenizer's size, so pi0_fast's greedy argmax over lm_head stays inside the
           tokenizer), ``image_token_index`` -> ``vocab_size`` (same "one past the end" relation).
    3. (pi0/pi05) ``PiGemmaForCausalLM(config=...)`` (the action expert) gets the same vocab
       shrink (its ``embed_tokens`` is deleted by LeRobot anyway; this just avoids a 257152 x
       width ``lm_head``).

    The instances created are still the real HF / LeRobot classes; nothing that runs at
    inference time is patched. Patches are restored on exit (they only matter during
    ``Policy.__init__``).
    """
    gemma = gemma or TINY_GEMMA
    siglip = siglip or TINY_SIGLIP
    patches = []
    for mod_name in _PI_MODELING_MODULES:
        mod = importlib.import_module(mod_name)
        gemma_config_cls = mod.GemmaConfig
        real_get_gemma_config = mod.get_gemma_config

        def tiny_get_gemma_config(variant, _cls=gemma_config_cls, _real=real_get_gemma_config):
            _real(variant)  # keep the real validation (raises on unknown variants)
            return _cls(**gemma[variant])

        real_paligemma_cls = mod.PaliGemmaForConditionalGenerationWithPiGemma

        def tiny_paligemma(config, _real=real_paligemma_cls):
            vc = config.vision_config
            for k, v in siglip.items():
                setattr(vc, k, v)
            vc.patch_size = max(1, vc.image_size // TINY_SIGLIP_TOKENS_PER_SIDE)
            vc.projection_dim = config.text_config.hidden_size
            config.projection_dim = config.text_config.hidden_size
            if vocab_size is not None:
                config.text_config.vocab_size = vocab_size
                config.vocab_size = vocab_size
                config._vocab_size = vocab_size  # noqa: SLF001 (LeRobot sets this legacy attr too)
                config.image_token_index = vocab_size
            config.text_config.num_image_tokens = (vc.image_size // vc.patch_size) ** 2
            return _real(config=config)

        patches.append(mock.patch.object(mod, "get_gemma_config", tiny_get_gemma_config))
        patches.append(mock.patch.object(mod, "PaliGemmaForConditionalGenerationWithPiGemma", tiny_paligemma))

        if hasattr(mod, "PiGemmaForCausalLM"):
            real_expert_cls = mod.PiGemmaForCausalLM

            def tiny_expert(config, _real=real_expert_cls):
                if vocab_size is not None:
                    config.vocab_size = vocab_size
                return _real(config=config)

            patches.append(mock.patch.object(mod, "PiGemmaForCausalLM", tiny_expert))

    with contextlib.ExitStack() as stack:
        for p in patches:
            stack.enter_context(p)
        yield


# --------------------------------------------------------------------------------------
# Configs
# --------------------------------------------------------------------------------------
# Explicit vanilla classes. NOT resolved through the draccus registry / get_policy_class:
# a plugin (e.g. lerobot_care.registry.install()) may re-point "pi0" etc. at its subclasses.
_VANILLA_CLASSES: dict[str, tuple[str, str, str]] = {
    # type: (package, config class, policy class); modules are <package>.configuration_<type> etc.
    "pi0": ("lerobot.policies.pi0", "PI0Config", "PI0Policy"),
    "pi05": ("lerobot.policies.pi05", "PI05Config", "PI05Policy"),
    "pi0_fast": ("lerobot.policies.pi0_fast", "PI0FastConfig", "PI0FastPolicy"),
    "smolvla": ("lerobot.policies.smolvla", "SmolVLAConfig", "SmolVLAPolicy"),
    "xvla": ("lerobot.policies.xvla", "XVLAConfig", "XVLAPolicy"),
    "act": ("lerobot.policies.act", "ACTConfig", "ACTPolicy"),
    "diffusion": ("lerobot.policies.diffusion", "DiffusionConfig", "DiffusionPolicy"),
}


def _check_type(policy_type: str) -> tuple[str, str, str]:
    if policy_type not in _VANILLA_CLASSES:
        raise ValueError(f"Unsupported policy type {policy_type!r}; expected one of {SUPPORTED_POLICY_TYPES}")
    return _VANILLA_CLASSES[policy_type]


def vanilla_config_cls(policy_type: str) -> type[PreTrainedConfig]:
    """The stock LeRobot config class for ``policy_type`` (independent of registry patches)."""
    pkg, cfg_name, _ = _check_type(policy_type)
    return getattr(importlib.import_module(f"{pkg}.configuration_{policy_type}"), cfg_name)


def vanilla_policy_cls(policy_type: str) -> type:
    """The stock LeRobot policy class for ``policy_type`` (independent of registry patches)."""
    pkg, _, pol_name = _check_type(policy_type)
    return getattr(importlib.import_module(f"{pkg}.modeling_{policy_type}"), pol_name)


def vanilla_processor_factory(policy_type: str):
    """The stock ``make_<type>_pre_post_processors`` function."""
    pkg, _, _ = _check_type(policy_type)
    return getattr(importlib.import_module(f"{pkg}.processor_{policy_type}"), f"make_{policy_type}_pre_post_processors")


def _features(cameras: int, image_shape=IMAGE_SHAPE) -> tuple[dict, dict]:
    names = ["image", "image2", "image3", "image4"][:cameras]
    inputs = {OBS_STATE: PolicyFeature(type=FeatureType.STATE, shape=(STATE_DIM,))}
    for n in names:
        inputs[f"{OBS_IMAGES}.{n}"] = PolicyFeature(type=FeatureType.VISUAL, shape=tuple(image_shape))
    outputs = {ACTION: PolicyFeature(type=FeatureType.ACTION, shape=(ACTION_DIM,))}
    return inputs, outputs


def _tiny_kwargs(policy_type: str) -> dict[str, Any]:
    common = dict(device="cpu", push_to_hub=False)
    h, w = IMAGE_SHAPE[1:]
    if policy_type in ("pi0", "pi05"):
        return dict(
            common,
            chunk_size=CHUNK_SIZE,
            n_action_steps=N_ACTION_STEPS,
            max_state_dim=10,
            max_action_dim=10,
            num_inference_steps=2,
            image_resolution=(h, w),
            tokenizer_max_length=16 if policy_type == "pi0" else 40,
            dtype="float32",
        )
    if policy_type == "pi0_fast":
        fast_dir = tiny_fast_tokenizer_dir(N_ACTION_STEPS, ACTION_DIM)
        return dict(
            common,
            chunk_size=CHUNK_SIZE,
            n_action_steps=N_ACTION_STEPS,
            max_state_dim=10,
            max_action_dim=10,
            # pi0_fast's vision tower keeps the HF default image_size (224); LeRobot resizes to
            # `image_resolution` in `_preprocess_images`, so it must stay 224 (cheap here).
            image_resolution=(224, 224),
            tokenizer_max_length=40,
            text_tokenizer_name=tiny_paligemma_tokenizer_dir(_fast_vocab_size(fast_dir), 128),
            action_tokenizer_name=fast_dir,
            fast_skip_tokens=128,
            max_action_tokens=48,
            max_decoding_steps=12,
            # Random weights never emit the "Action:" prefix, which the default check asserts on.
            validate_action_token_prefix=False,
            dtype="float32",
        )
    if policy_type == "smolvla":
        return dict(
            common,
            chunk_size=CHUNK_SIZE,
            n_action_steps=N_ACTION_STEPS,
            max_state_dim=10,
            max_action_dim=10,
            vlm_model_name=tiny_smolvlm_dir(h),
            load_vlm_weights=False,
            num_vlm_layers=2,
            num_expert_layers=-1,
            self_attn_every_n_layers=2,
            expert_width_multiplier=0.75,
            resize_imgs_with_padding=(w, h),
            num_steps=2,
            tokenizer_max_length=16,
        )
    if policy_type == "xvla":
        tok_dir = tiny_text_tokenizer_dir()
        return dict(
            common,
            chunk_size=CHUNK_SIZE,
            n_action_steps=N_ACTION_STEPS,
            florence_config=tiny_florence_config(vocab_size=len(_load_tokenizer(tok_dir))),
            tokenizer_name=tok_dir,
            tokenizer_max_length=16,
            hidden_size=32,
            depth=1,
            num_heads=2,
            mlp_ratio=2.0,
            num_domains=2,
            len_soft_prompts=2,
            dim_time=8,
            max_len_seq=128,
            action_mode="auto",
            max_action_dim=10,
            max_state_dim=10,
            num_denoising_steps=2,
            dtype="float32",
        )
    if policy_type == "act":
        return dict(
            common,
            chunk_size=CHUNK_SIZE,
            n_action_steps=N_ACTION_STEPS,
            vision_backbone="resnet18",  # smallest allowed (must start with "resnet")
            pretrained_backbone_weights=None,
            dim_model=32,
            n_heads=2,
            dim_feedforward=64,
            n_encoder_layers=1,
            n_decoder_layers=1,
            n_vae_encoder_layers=1,
            latent_dim=8,
        )
    if policy_type == "diffusion":
        from lerobot_care.checkpoints import TINY_DIFFUSION

        return dict(common, **{**TINY_DIFFUSION, "horizon": CHUNK_SIZE, "n_action_steps": N_ACTION_STEPS,
                               "num_inference_steps": 2})
    raise ValueError(policy_type)


def make_tiny_config(
    policy_type: str,
    config_cls: type[PreTrainedConfig] | None = None,
    *,
    cameras: int = 1,
    **overrides: Any,
) -> PreTrainedConfig:
    """Smallest practical config of the real LeRobot config class (or a subclass of it).

    Features: ``observation.state`` (8,), ``cameras`` x ``observation.images.image[N]``
    (3, 32, 32), ``action`` (7,). ``chunk_size`` (diffusion: ``horizon``) = 8,
    ``n_action_steps`` = 4. ``overrides`` are passed to the config constructor last.
    """
    vanilla = vanilla_config_cls(policy_type)
    cls = config_cls or vanilla
    if not issubclass(cls, vanilla):
        raise TypeError(f"config_cls {cls} must be a subclass of {vanilla}")
    inputs, outputs = _features(cameras)
    kwargs = dict(_tiny_kwargs(policy_type), input_features=inputs, output_features=outputs)
    kwargs.update(overrides)
    return cls(**kwargs)


# --------------------------------------------------------------------------------------
# Dataset stats
# --------------------------------------------------------------------------------------
def make_tiny_dataset_stats(config: PreTrainedConfig) -> dict[str, dict[str, torch.Tensor]]:
    """Synthetic stats with every key any NormalizationMode needs (mean/std/min/max/q01..q99).

    Vectors: mean=0, std=1, min=-2, max=2, q01=-1.5, q10=-1, q50=0, q90=1, q99=1.5.
    Images: per-channel (3,1,1) mean=0.5, std=0.25, min=0, max=1, quantiles in [0,1].
    """
    stats: dict[str, dict[str, torch.Tensor]] = {}
    feats = {**(config.input_features or {}), **(config.output_features or {})}
    for key, ft in feats.items():
        if ft.type is FeatureType.VISUAL:
            shape = (ft.shape[0], 1, 1)
            vals = dict(mean=0.5, std=0.25, min=0.0, max=1.0, q01=0.01, q10=0.1, q50=0.5, q90=0.9, q99=0.99)
        else:
            shape = tuple(ft.shape)
            vals = dict(mean=0.0, std=1.0, min=-2.0, max=2.0, q01=-1.5, q10=-1.0, q50=0.0, q90=1.0, q99=1.5)
        stats[key] = {k: torch.full(shape, v, dtype=torch.float32) for k, v in vals.items()}
        stats[key]["count"] = torch.tensor([1000])
    return stats


# --------------------------------------------------------------------------------------
# Policies
# --------------------------------------------------------------------------------------
@contextlib.contextmanager
def tiny_construction_env(policy_type: str, config: PreTrainedConfig) -> Iterator[None]:
    """Everything needed (offline) while a tiny policy and its processors are constructed.

    pi0/pi05: PaliGemma tokenizer redirect + ``shrink_pi_models``; pi0_fast: FAST processor
    redirect + ``shrink_pi_models``; other types: nothing. Also wrap
    ``Policy.from_pretrained(dir)`` / ``make_pre_post_processors(cfg, pretrained_path=dir)`` of a
    saved tiny policy in it (otherwise pi* would be rebuilt at full size / hit the Hub).
    """
    with contextlib.ExitStack() as stack:
        if policy_type in ("pi0", "pi05"):
            tok_dir = tiny_paligemma_tokenizer_dir(0, 128)
            stack.enter_context(offline_hub_redirects(tokenizers={PALIGEMMA_TOKENIZER_HUB_ID: tok_dir}))
            stack.enter_context(shrink_pi_models(vocab_size=len(_load_tokenizer(tok_dir))))
        elif policy_type == "pi0_fast":
            fast_dir = config.action_tokenizer_name
            stack.enter_context(
                offline_hub_redirects(
                    # ActionTokenizerProcessorStep.get_config() does not serialize
                    # `paligemma_tokenizer_name`, so a reloaded pipeline falls back to the
                    # hard-coded Hub id: map it to the same local stand-in.
                    tokenizers={PALIGEMMA_TOKENIZER_HUB_ID: config.text_tokenizer_name},
                    processors={fast_dir: functools.partial(load_tiny_fast_processor, fast_dir)},
                )
            )
            vocab = len(_load_tokenizer(config.text_tokenizer_name))
            stack.enter_context(shrink_pi_models(vocab_size=vocab))
        yield


def _make_processors(policy_type: str, config: PreTrainedConfig, stats):
    """LeRobot's real processor factory; vanilla processor function for foreign config subclasses.

    ``make_pre_post_processors`` resolves ``make_{config.type}_pre_post_processors`` from the
    config class' module (``configuration_*`` -> ``processor_*``). A plugin subclass that lives
    elsewhere / is registered under another name may not resolve; then the vanilla
    ``lerobot.policies.<type>.processor_<type>.make_<type>_pre_post_processors`` is called
    directly with the same arguments (this is exactly what the factory would call for the
    vanilla config).
    """
    from lerobot.policies.factory import make_pre_post_processors

    if type(config) is vanilla_config_cls(policy_type):
        return make_pre_post_processors(config, dataset_stats=stats)
    try:
        return make_pre_post_processors(config, dataset_stats=stats)
    except (ValueError, TypeError, ModuleNotFoundError, AttributeError) as e:
        logger.info("Processor factory did not resolve %s (%s); using vanilla %s processors", type(config), e, policy_type)
        return vanilla_processor_factory(policy_type)(config, dataset_stats=stats)


def make_tiny_policy(
    policy_type: str,
    config_cls: type[PreTrainedConfig] | None = None,
    policy_cls: type | None = None,
    seed: int = 0,
    *,
    config: PreTrainedConfig | None = None,
    **overrides: Any,
):
    """Build ``(policy, preprocessor, postprocessor)`` with tiny random weights, offline.

    ``policy_cls`` defaults to the vanilla LeRobot class for ``policy_type`` (a subclass may be
    given). Weights are drawn after ``torch.manual_seed(seed)``. The policy is in eval mode
    and on CPU. A prepared ``config`` (e.g. from ``make_tiny_config``) may be passed instead
    of ``config_cls`` / ``overrides``.
    """
    if config is None:
        config = make_tiny_config(policy_type, config_cls, **overrides)
    elif config_cls is not None or overrides:
        raise ValueError("pass either `config` or `config_cls`/overrides, not both")
    vanilla_policy = vanilla_policy_cls(policy_type)
    cls = policy_cls or vanilla_policy
    if not issubclass(cls, vanilla_policy):
        raise TypeError(f"policy_cls {cls} must be a subclass of {vanilla_policy}")

    torch.manual_seed(seed)
    with tiny_construction_env(policy_type, config):
        policy = cls(config)
        policy.to("cpu")
        policy.eval()
        # After __init__: validate_features() may have added features (e.g. empty cameras).
        stats = make_tiny_dataset_stats(config)
        preprocessor, postprocessor = _make_processors(policy_type, config, stats)
    return policy, preprocessor, postprocessor


# --------------------------------------------------------------------------------------
# Batches
# --------------------------------------------------------------------------------------
def make_tiny_batch(
    config: PreTrainedConfig,
    batch_size: int,
    seed: int = 0,
    task: str | list[str] = "pick up the cube",
) -> dict[str, Any]:
    """Raw observation dict as LeRobot's env preprocessing hands it to the policy preprocessor.

    ``observation.state`` float32 (B, 8) ~ N(0, 1); every real camera in
    ``config.image_features`` float32 (B, 3, H, W) in [0, 1] (placeholder ``empty_camera_*``
    features added by some policies' ``validate_features`` are omitted, as envs don't
    produce them); ``task``: list of B strings.
    """
    g = torch.Generator().manual_seed(seed)
    batch: dict[str, Any] = {}
    state_ft = config.robot_state_feature
    state_dim = state_ft.shape[0] if state_ft is not None else STATE_DIM
    batch[OBS_STATE] = torch.randn(batch_size, state_dim, generator=g, dtype=torch.float32)
    for key, ft in config.image_features.items():
        if ".empty_camera_" in key:
            continue
        batch[key] = torch.rand(batch_size, *ft.shape, generator=g, dtype=torch.float32)
    if isinstance(task, str):
        task = [task] * batch_size
    if len(task) != batch_size:
        raise ValueError("len(task) must equal batch_size")
    batch["task"] = list(task)
    return batch


__all__ = [
    "SUPPORTED_POLICY_TYPES",
    "STATE_DIM",
    "ACTION_DIM",
    "IMAGE_SHAPE",
    "CHUNK_SIZE",
    "N_ACTION_STEPS",
    "make_tiny_config",
    "make_tiny_policy",
    "make_tiny_batch",
    "make_tiny_dataset_stats",
    "vanilla_config_cls",
    "vanilla_policy_cls",
    "vanilla_processor_factory",
    "shrink_pi_models",
    "offline_hub_redirects",
    "tiny_construction_env",
    "predict_action_chunk_online",
    "tiny_paligemma_tokenizer_dir",
    "tiny_fast_tokenizer_dir",
    "tiny_smolvlm_dir",
    "tiny_text_tokenizer_dir",
    "tiny_florence_config",
    "load_tiny_fast_processor",
]


# --------------------------------------------------------------------------------------
# Calling predict_action_chunk the way select_action does
# --------------------------------------------------------------------------------------
def predict_action_chunk_online(policy, batch: dict[str, Any], **kwargs: Any) -> torch.Tensor:
    """Call ``policy.predict_action_chunk`` on a *preprocessed single-step* batch, keeping the
    policy's observation state exactly as ``select_action`` would.

    * diffusion: ``predict_action_chunk`` does not populate the observation queues and, with
      empty queues, expects time-stacked inputs (state ``(B, n_obs_steps, D)``); with a plain
      ``(B, D)`` state it fails (``assert n_obs_steps == self.config.n_obs_steps``,
      modeling_diffusion.py:320). So we do what ``select_action`` does first
      (modeling_diffusion.py:147-154): drop ``action``, stack the cameras into
      ``observation.images`` and ``populate_queues``; then ``predict_action_chunk`` reads the
      last ``n_obs_steps`` observations from the queues (modeling_diffusion.py:111-113).
      Call this on *every* env step (also when not re-planning) so the queues stay current.
    * all others: ``predict_action_chunk`` is already self-contained (smolvla / xvla populate
      their own queues inside it), so it is called directly.
    """
    if any(c.__module__ == "lerobot.policies.diffusion.modeling_diffusion" for c in type(policy).__mro__):
        from lerobot.policies.utils import populate_queues

        batch = dict(batch)
        batch.pop(ACTION, None)
        if policy.config.image_features:
            batch[OBS_IMAGES] = torch.stack([batch[k] for k in policy.config.image_features], dim=-4)
        policy._queues = populate_queues(policy._queues, batch)  # noqa: SLF001
    return policy.predict_action_chunk(batch, **kwargs)
