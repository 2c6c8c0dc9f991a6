"""CARE's cost against the chunk inference it follows, measured in one run on the same model.

Prints three figures:
1. the pure rule, select_execution_length, at batch 64 (goal: <= 50 us per decision);
2. per inference on a real LeRobot ACT (LeRobot's default size, random weights, CPU): the chunk
   inference time vs. the CARE decision + buffer bookkeeping that follows it, and their ratio;
3. total select_action latency over an episode, CARE vs. vanilla, with CARE pinned to vanilla's
   schedule (tau=1e9, init_length=H_max=n_action_steps) so both run the same number of inferences
   and the ratio is CARE's overhead alone (goal: <= 1.001x; the paper reports 1.003x on GPU).

Usage: python benchmarks/bench_care_overhead.py [--steps 150] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from lerobot.configs.types import FeatureType, PolicyFeature
from lerobot.policies.act.configuration_act import ACTConfig
from lerobot.policies.act.modeling_act import ACTPolicy
from lerobot.policies.factory import get_policy_class, make_policy_config

import lerobot_care  # noqa: F401
from lerobot_care.care.config import CareConfig
from lerobot_care.care.selection import select_execution_length

H = 15  # the paper's execution length / cap
FEATURES = {
    "observation.state": PolicyFeature(FeatureType.STATE, (8,)),
    "observation.images.image": PolicyFeature(FeatureType.VISUAL, (3, 224, 224)),
}
ACTION = {"action": PolicyFeature(FeatureType.ACTION, (7,))}


def time_rule(batch: int, iters: int) -> float:
    g = torch.Generator().manual_seed(0)
    chunk = torch.randn(batch, 50, 7, generator=g)
    ref = chunk[:, :H] + 0.05 * torch.randn(batch, H, 7, generator=g)
    for _ in range(200):
        select_execution_length(chunk, ref, tau=1.5, gamma=0.85, max_length=H)
    t0 = time.perf_counter()
    for _ in range(iters):
        select_execution_length(chunk, ref, tau=1.5, gamma=0.85, max_length=H)
    return (time.perf_counter() - t0) / iters


def make(care: CareConfig | None):
    kw = dict(chunk_size=50, n_action_steps=H, device="cpu", pretrained_backbone_weights=None)
    if care is None:
        cfg, cls = ACTConfig(**kw), ACTPolicy
    else:
        cfg, cls = make_policy_config("act", care=care, **kw), get_policy_class("act")
    cfg.input_features, cfg.output_features = dict(FEATURES), dict(ACTION)
    torch.manual_seed(0)
    return cls(cfg).eval()


def episode(policy, observations) -> float:
    policy.reset()
    total = 0.0
    with torch.inference_mode():
        for obs in observations:
            t0 = time.perf_counter()
            policy.select_action(obs)
            total += time.perf_counter() - t0
    return total


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))

    rule_us = time_rule(64, 2000) * 1e6
    print(f"[1] select_execution_length, batch 64, K=50, D=7, H_max={H}: {rule_us:.1f} us per decision")

    vanilla = make(None)
    care = make(CareConfig(tau=1e9, max_length=H, init_length=H))
    care.load_state_dict(vanilla.state_dict())
    g = torch.Generator().manual_seed(1)
    obs = [
        {"observation.state": torch.randn(1, 8, generator=g), "observation.images.image": torch.rand(1, 3, 224, 224, generator=g)}
        for _ in range(args.steps)
    ]

    # [2] per-inference: chunk inference vs. the CARE step that follows it (same model, same inputs).
    chunk_times, decide_times = [], []
    with torch.inference_mode():
        care.reset()
        care.select_action(dict(obs[0]))  # cold start creates the buffer
        buf = care._care_buffer
        idx = torch.arange(1)
        for o in obs[1:40]:
            t0 = time.perf_counter()
            chunk = care.predict_action_chunk(dict(o))
            t1 = time.perf_counter()
            ref, _ = buf.reference(idx, H)
            lengths, _ = select_execution_length(chunk, ref, tau=1.5, gamma=0.85, max_length=H)
            buf.start(idx, chunk, lengths)
            t2 = time.perf_counter()
            chunk_times.append(t1 - t0)
            decide_times.append(t2 - t1)
    c, d = statistics.median(chunk_times), statistics.median(decide_times)
    print(f"[2] ACT (default size, CPU): chunk inference {c * 1e3:.2f} ms, CARE decision {d * 1e6:.1f} us, "
          f"(inference + decision) / inference = {(c + d) / c:.5f}x")

    # [3] whole-episode policy latency, interleaved to share machine drift.
    ratios = []
    for _ in range(args.repeats):
        tv = episode(vanilla, obs)
        tc = episode(care, obs)
        ratios.append(tc / tv)
        print(f"    episode of {args.steps} steps: vanilla {tv:.3f} s, CARE {tc:.3f} s, ratio {tc / tv:.4f}x")
    n_inf = len({r.step for r in care.care_telemetry})
    print(f"[3] total select_action latency CARE / vanilla (same {n_inf} inferences): "
          f"median {statistics.median(ratios):.4f}x over {args.repeats} paired runs")


if __name__ == "__main__":
    main()
