"""Copy a trained checkpoint into the package with bf16 weights (``python -m lerobot_care.assets.embed``).

Only the weights change dtype; config and processors are copied as they are. LeRobot loads the bf16
tensors into its fp32 model (``load_state_dict`` casts), so the embedded policy computes in fp32 with
weights rounded to bf16. Evaluate the embedded copy itself: it is what the results' fingerprints hash.
"""

import shutil
import sys
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

KEEP = ("config.json", "policy_preprocessor.json", "policy_postprocessor.json")


def embed(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True, exist_ok=True)
    for p in src.iterdir():
        if p.name in KEEP or (p.name.startswith("policy_") and p.suffix == ".safetensors"):
            shutil.copy2(p, dst / p.name)
    weights = load_file(src / "model.safetensors")
    save_file({k: (v.to(torch.bfloat16) if v.is_floating_point() else v) for k, v in weights.items()},
              dst / "model.safetensors")
    return dst


if __name__ == "__main__":
    out = embed(Path(sys.argv[1]), Path(sys.argv[2]))
    size = sum(p.stat().st_size for p in out.iterdir()) / 2**20
    print(f"embedded {sys.argv[1]} -> {out} ({size:.1f} MiB)")
