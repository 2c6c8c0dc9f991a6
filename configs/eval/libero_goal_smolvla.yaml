# lerobot-care-sweep --config_path=configs/eval/libero_goal_smolvla.yaml --policy_path=<smolvla LIBERO checkpoint>
include: [suites/libero_goal.yaml, models/smolvla_libero.yaml]
