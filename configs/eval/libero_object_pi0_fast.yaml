# lerobot-care-sweep --config_path=configs/eval/libero_object_pi0_fast.yaml --policy_path=<pi0_fast LIBERO checkpoint>
include: [suites/libero_object.yaml, models/pi0_fast_libero.yaml]
