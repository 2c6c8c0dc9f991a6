# lerobot-care-sweep --config_path=configs/eval/libero_spatial_xvla.yaml --policy_path=<xvla LIBERO checkpoint>
include: [suites/libero_spatial.yaml, models/xvla_libero.yaml]
