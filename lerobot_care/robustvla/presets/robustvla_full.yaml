# RobustVLA baseline of the CARE paper for ACT and Diffusion: 8,000 updates of full fine-tuning (no LoRA:
# LeRobot defines no LoRA targets for them, and they are small), RobustVLA's objective on.
# Use: lerobot-train --config_path=<this file> --policy.path=<checkpoint> --dataset.repo_id=<dataset>
# Flags on the command line override the values here. Evaluate checkpoints/008000 (the last one).
steps: 8000
policy:
  path: REPLACE_WITH_BASE_CHECKPOINT  # always pass --policy.path=<checkpoint dir or Hub id>
  robustvla:
    enabled: true
