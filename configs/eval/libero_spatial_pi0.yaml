# lerobot-care-sweep --config_path=configs/eval/libero_spatial_pi0.yaml --policy_path=<pi0 LIBERO checkpoint>
include: [suites/libero_spatial.yaml, models/pi0_libero.yaml]
