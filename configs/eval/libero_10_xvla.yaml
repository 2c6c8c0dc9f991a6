# lerobot-care-sweep --config_path=configs/eval/libero_10_xvla.yaml --policy_path=<xvla LIBERO checkpoint>
include: [suites/libero_10.yaml, models/xvla_libero.yaml]
