# pi05 on LIBERO: vanilla executes H=15 (the paper's best clean H); CARE uses tau=1.0, gamma=0.85, cap 15, H_init=1.
model: pi05
execution_length: 15
methods:
  vanilla: ["--n_action_steps=15"]
  care: ["--care.tau=1.0", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
