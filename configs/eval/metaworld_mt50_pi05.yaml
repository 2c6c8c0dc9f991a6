# lerobot-care-sweep --config_path=configs/eval/metaworld_mt50_pi05.yaml --policy_path=<pi05 Meta-World checkpoint>
include: [suites/metaworld_mt50.yaml, models/pi05_metaworld.yaml]
