# lerobot-care-sweep --config_path=configs/eval/libero_object_smolvla.yaml --policy_path=<smolvla LIBERO checkpoint>
include: [suites/libero_object.yaml, models/smolvla_libero.yaml]
