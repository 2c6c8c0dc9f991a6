# lerobot-care-sweep --config_path=configs/eval/libero_10_pi0_fast.yaml --policy_path=<pi0_fast LIBERO checkpoint>
include: [suites/libero_10.yaml, models/pi0_fast_libero.yaml]
