# lerobot-care-sweep --config_path=configs/eval/libero_10_pi05.yaml --policy_path=<pi05 LIBERO checkpoint>
include: [suites/libero_10.yaml, models/pi05_libero.yaml]
