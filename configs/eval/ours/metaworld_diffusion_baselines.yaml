# The project's Diffusion Policy (the stochastic model AAC needs; scripts/train_metaworld_diffusion.sh) on
# one Meta-World task under the main protocol's settings (metaworld_act_base.yaml: 300-step episodes,
# the 20 vanilla inference steps as the grid, 10 episodes per step, paired seeds): vanilla H = 15, CARE,
# initial 1 and AAC (N = 20 samples from the policy's own DDIM sampler, the seed paper's settings).
# Data loss only: AAC costs about 20 chunk samples per decision.
#   lerobot-care-sweep --config_path=configs/eval/ours/metaworld_diffusion_baselines.yaml \
#     --env.task=button-press-topdown-v3 --policy_path=<diffusion checkpoint> \
#     --output_dir=results/metaworld_diffusion/baselines/button-press-topdown-v3
include: metaworld_act_base.yaml
model: diffusion
perturbations: [data_loss]
grid: [0, 15, 30, 45, 60, 75, 90, 105, 120, 135, 150, 165, 180, 195, 210, 225, 240, 255, 270, 285]
methods:
  vanilla_h15: ["--n_action_steps=15"]
  care: ["--n_action_steps=15", "--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
  initial_1: ["--care.strategy=initial_1", "--care.length=15", "--care.init_length=1"]
  aac: ["--care.strategy=aac"]
