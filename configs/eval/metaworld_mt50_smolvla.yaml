# lerobot-care-sweep --config_path=configs/eval/metaworld_mt50_smolvla.yaml --policy_path=<smolvla Meta-World checkpoint>
include: [suites/metaworld_mt50.yaml, models/smolvla_metaworld.yaml]
