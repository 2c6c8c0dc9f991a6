# The README's main command (lerobot-care-demo): a REDUCED one-step perturbation comparison, Vanilla
# (H = 15) vs CARE, with the embedded ACT on Meta-World push-v3. Reduced: data loss only, the first six
# vanilla inference steps (0-75, the phase before the typical success at ~70-150 steps), 10 episodes per
# step and 10 clean episodes. The full protocol is configs/eval/ours/metaworld_act.yaml.
include: metaworld_act_base.yaml
suite: metaworld_demo
perturbations: [data_loss]
grid: [0, 15, 30, 45, 60, 75]
episodes_per_step: 10
clean_episodes: 10
batch_size: 10
methods:
  vanilla_h15: ["--n_action_steps=15"]
  care: ["--n_action_steps=15", "--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
