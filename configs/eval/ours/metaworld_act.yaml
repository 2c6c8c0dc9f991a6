# The project's own result: a small ACT trained here on one Meta-World task from scripted-expert
# demonstrations (scripts/train_metaworld_act.sh), evaluated with the paper's Meta-World settings
# (Appendix "Experiments on Meta-World"): 300-step episodes, every vanilla inference step is an
# intervention step, 10 episodes per step, motion blur / random state / data loss, paired seeds.
# Renders at 128x128 without shadows, as the training demonstrations were recorded.
#   lerobot-care-sweep --config_path=configs/eval/ours/metaworld_act.yaml --env.task=push-v3 \
#     --policy_path=<act checkpoint for push-v3> --output_dir=results/metaworld_act/push-v3
include: ../base.yaml
suite: metaworld_ours
model: act
max_episode_steps: 300
perturbations: [motion_blur, random_state, data_loss]
episodes_per_step: 10
clean_episodes: 10
batch_size: 10
seed: 1000  # demonstrations used seeds 0..~60: evaluation seeds are held out
execution_length: 15
env:
  type: metaworld
  task: push-v3
  image_size: 128
  shadows: false
methods:
  vanilla_h15: ["--n_action_steps=15"]
  care: ["--n_action_steps=15", "--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
