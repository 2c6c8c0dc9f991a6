# RobustVLA baseline of the CARE paper (appendix "Baseline Implementation") for the five VLAs:
# 8,000 updates, LoRA rank 32 through LeRobot's own PEFT support, RobustVLA's objective on.
# Use: lerobot-train --config_path=<this file> --policy.path=<base checkpoint dir or Hub id> --dataset.repo_id=<dataset>
# LeRobot has default LoRA targets for pi0, pi0.5 and SmolVLA; for pi0-FAST and X-VLA also pass --peft.target_modules=...
# Flags on the command line override the values here. Evaluate checkpoints/008000 (the last one).
steps: 8000
peft:
  method_type: LORA
  r: 32
policy:
  path: REPLACE_WITH_BASE_CHECKPOINT  # always pass --policy.path=<checkpoint dir or Hub id>
  robustvla:
    enabled: true
