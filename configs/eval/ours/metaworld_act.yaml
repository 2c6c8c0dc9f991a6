# The one-step perturbation protocol for the project's ACT (settings in metaworld_act_base.yaml).
# Methods: vanilla at the paper's H = 15, vanilla at the best clean H of the H sweep, and CARE with the
# paper's Meta-World settings. A fixed-H method whose H divides 15 is swept on the H = 15 grid (every
# grid step is one of its inference steps); scripts/run_metaworld_experiment.sh adds it per task.
#   lerobot-care-sweep --config_path=configs/eval/ours/metaworld_act.yaml --env.task=push-v3 \
#     --policy_path=<act checkpoint for push-v3> --output_dir=results/metaworld_act/protocol/push-v3
include: metaworld_act_base.yaml
grid: [0, 15, 30, 45, 60, 75, 90, 105, 120, 135, 150, 165, 180, 195, 210, 225, 240, 255, 270, 285]
methods:
  vanilla_h15: ["--n_action_steps=15"]
  care: ["--n_action_steps=15", "--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
