# The project's own result: a small ACT trained here on one Meta-World task from scripted-expert
# demonstrations (scripts/train_metaworld_act.sh), evaluated with the paper's Meta-World settings
# (Appendix "Experiments on Meta-World"): 300-step episodes, every vanilla inference step is an
# intervention step, 10 episodes per step, motion blur / random state / data loss, paired seeds.
# Renders at 128x128 without shadows, as the training demonstrations were recorded.
# Shared by metaworld_act.yaml (the perturbation protocol) and metaworld_act_hsweep.yaml (clean H sweep).
include: ../base.yaml
suite: metaworld_ours
model: act
max_episode_steps: 300
perturbations: [data_loss, random_state, motion_blur]  # run in this order (data loss is the paper's headline)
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
