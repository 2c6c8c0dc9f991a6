# lerobot-care-sweep --config_path=configs/eval/libero_goal_pi0.yaml --policy_path=<pi0 LIBERO checkpoint>
include: [suites/libero_goal.yaml, models/pi0_libero.yaml]
