# lerobot-care-sweep --config_path=configs/eval/libero_object_xvla.yaml --policy_path=<xvla LIBERO checkpoint>
include: [suites/libero_object.yaml, models/xvla_libero.yaml]
