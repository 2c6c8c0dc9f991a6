# lerobot-care-sweep --config_path=configs/eval/cost/libero_smolvla.yaml --policy_path=<smolvla LIBERO checkpoint> --output_dir=outputs/cost/smolvla
include: [libero.yaml, ../models/smolvla_libero.yaml]
