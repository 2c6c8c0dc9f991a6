include: ../../../../configs/eval/ours/metaworld_act.yaml
methods:
  vanilla_h15: [--n_action_steps=15]
  care: [--n_action_steps=15, --care.tau=1.5, --care.gamma=0.85, --care.max_length=15, --care.init_length=1]
