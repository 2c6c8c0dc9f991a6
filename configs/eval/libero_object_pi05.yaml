# lerobot-care-sweep --config_path=configs/eval/libero_object_pi05.yaml --policy_path=<pi05 LIBERO checkpoint>
include: [suites/libero_object.yaml, models/pi05_libero.yaml]
