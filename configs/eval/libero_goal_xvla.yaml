# lerobot-care-sweep --config_path=configs/eval/libero_goal_xvla.yaml --policy_path=<xvla LIBERO checkpoint>
include: [suites/libero_goal.yaml, models/xvla_libero.yaml]
