# lerobot-care-sweep --config_path=configs/eval/libero_10_smolvla.yaml --policy_path=<smolvla LIBERO checkpoint>
include: [suites/libero_10.yaml, models/smolvla_libero.yaml]
