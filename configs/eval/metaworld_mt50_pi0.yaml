# lerobot-care-sweep --config_path=configs/eval/metaworld_mt50_pi0.yaml --policy_path=<pi0 Meta-World checkpoint>
include: [suites/metaworld_mt50.yaml, models/pi0_metaworld.yaml]
