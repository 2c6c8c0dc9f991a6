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


def episode(policy, observations) -> list[float]:
    """Per-step select_action wall times of one episode."""
    policy.reset()
    times = []
    with torch.inference_mode():
        for obs in observations:
            t0 = time.perf_counter()
            policy.select_action(obs)
            times.append(time.perf_counter() - t0)
    return times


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
            chunk_times.append(time.perf_counter() - t0)
            for _ in range(20):  # the decision CARE runs after each inference, repeated for a stable figure
                t1 = time.perf_counter()
                ref, _ = buf.reference(idx, H)
                lengths, _ = select_execution_length(chunk, ref, tau=1.5, gamma=0.85, max_length=H)
                buf.start(idx, chunk, lengths)
                decide_times.append(time.perf_counter() - t1)
    c, d = statistics.median(chunk_times), statistics.median(decide_times)
    print(f"[2] ACT (default size, CPU): chunk inference {c * 1e3:.2f} ms, CARE decision {d * 1e6:.1f} us, "
          f"(inference + decision) / inference = {(c + d) / c:.5f}x")

    # [3] whole-episode policy latency, interleaved to share machine drift. Both run the same schedule
    # (an inference every H steps), so steps split into inference steps and queue-pop steps.
    infer_steps = set(range(0, args.steps, H))
    per = {"vanilla": {"inf": [], "pop": [], "total": []}, "care": {"inf": [], "pop": [], "total": []}}
    ratios = []
    for _ in range(args.repeats):
        for name, policy in (("vanilla", vanilla), ("care", care)):
            times = episode(policy, obs)
            per[name]["total"].append(sum(times))
            per[name]["inf"] += [t for i, t in enumerate(times) if i in infer_steps]
            per[name]["pop"] += [t for i, t in enumerate(times) if i not in infer_steps]
        ratios.append(per["care"]["total"][-1] / per["vanilla"]["total"][-1])
        print(f"    episode of {args.steps} steps: vanilla {per['vanilla']['total'][-1]:.3f} s, "
              f"CARE {per['care']['total'][-1]:.3f} s, ratio {ratios[-1]:.4f}x")
    assert sorted({r.step for r in care.care_telemetry}) == sorted(infer_steps), "schedules differ"
    n_inf, n_pop = len(infer_steps), args.steps - len(infer_steps)
    med = {k: {m: statistics.median(v[m]) for m in ("inf", "pop")} for k, v in per.items()}
    composed = {k: n_inf * med[k]["inf"] + n_pop * med[k]["pop"] for k in med}
    print(f"    median step time, inference steps: vanilla {med['vanilla']['inf'] * 1e3:.2f} ms, "
          f"CARE {med['care']['inf'] * 1e3:.2f} ms; queue-pop steps: vanilla {med['vanilla']['pop'] * 1e6:.1f} us, "
          f"CARE {med['care']['pop'] * 1e6:.1f} us")
    print(f"[3] total select_action latency CARE / vanilla ({n_inf} inferences, {args.steps} steps): "
          f"from per-step medians {composed['care'] / composed['vanilla']:.4f}x; "
          f"paired whole episodes median {statistics.median(ratios):.4f}x over {args.repeats} runs")


if __name__ == "__main__":
    main()
