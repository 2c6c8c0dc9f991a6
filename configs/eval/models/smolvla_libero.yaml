# smolvla on LIBERO: vanilla executes H=10 (the paper's best clean H); CARE uses tau=1.5, gamma=0.85, cap 15, H_init=1.
model: smolvla
execution_length: 10
methods:
  vanilla: ["--n_action_steps=10"]
  care: ["--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
