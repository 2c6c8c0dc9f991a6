# lerobot-care-sweep --config_path=configs/eval/cost/libero_pi0_fast.yaml --policy_path=<pi0_fast LIBERO checkpoint> --output_dir=outputs/cost/pi0_fast
# The paper's figure averages pi0, pi05, SmolVLA and X-VLA only (VLA-Corrector does not support
# pi0-FAST); this file measures pi0-FAST's vanilla and CARE costs all the same.
include: [libero.yaml, ../models/pi0_fast_libero.yaml]
