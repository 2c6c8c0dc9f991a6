# lerobot-care-sweep --config_path=configs/eval/libero_spatial_smolvla.yaml --policy_path=<smolvla LIBERO checkpoint>
include: [suites/libero_spatial.yaml, models/smolvla_libero.yaml]
