"""Checkpoints shipped inside the package, so that the main command runs with no download.

``act_metaworld_push-v3``: the project's ACT for Meta-World push-v3 (128x128, no shadows), trained
here with the stock ``lerobot-train`` on scripted-expert demonstrations (README, "Meta-World"),
weights stored in bf16 to keep it under 32 MB. Load it like any checkpoint directory:
``lerobot-eval --policy.path=$(python -c "import lerobot_care.assets as a; print(a.path())") ...``.
"""

from pathlib import Path

EMBEDDED = "act_metaworld_push-v3"


def path(name: str = EMBEDDED) -> Path:
    """The directory of an embedded checkpoint (a LeRobot ``pretrained_model`` layout)."""
    p = Path(__file__).parent / name
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"no embedded checkpoint {name!r} under {p.parent}")
    return p


if __name__ == "__main__":
    print(path())
