# lerobot-care-sweep --config_path=configs/eval/cost/libero_pi0.yaml --policy_path=<pi0 LIBERO checkpoint> --output_dir=outputs/cost/pi0
include: [libero.yaml, ../models/pi0_libero.yaml]
