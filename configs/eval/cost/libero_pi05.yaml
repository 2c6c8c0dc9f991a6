# lerobot-care-sweep --config_path=configs/eval/cost/libero_pi05.yaml --policy_path=<pi05 LIBERO checkpoint> --output_dir=outputs/cost/pi05
include: [libero.yaml, ../models/pi05_libero.yaml]
