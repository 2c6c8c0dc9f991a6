# Clean-only H sweep for the project's ACT: picks the "best clean H" vanilla baseline ({5, 10, 15}).
#   lerobot-care-sweep --config_path=configs/eval/ours/metaworld_act_hsweep.yaml --env.task=push-v3 \
#     --policy_path=<ckpt> --output_dir=results/metaworld_act_hsweep/push-v3
include: metaworld_act_base.yaml
perturbations: []
clean_episodes: 20
methods:
  fixed_h5: ["--n_action_steps=5"]
  fixed_h10: ["--n_action_steps=10"]
  fixed_h15: ["--n_action_steps=15"]
