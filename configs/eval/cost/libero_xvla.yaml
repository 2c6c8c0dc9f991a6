# lerobot-care-sweep --config_path=configs/eval/cost/libero_xvla.yaml --policy_path=<xvla LIBERO checkpoint> --output_dir=outputs/cost/xvla
include: [libero.yaml, ../models/xvla_libero.yaml]
