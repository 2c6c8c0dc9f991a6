# lerobot-care-sweep --config_path=configs/eval/libero_10_pi0.yaml --policy_path=<pi0 LIBERO checkpoint>
include: [suites/libero_10.yaml, models/pi0_libero.yaml]
