# lerobot-care-sweep --config_path=configs/eval/libero_goal_pi05.yaml --policy_path=<pi05 LIBERO checkpoint>
include: [suites/libero_goal.yaml, models/pi05_libero.yaml]
