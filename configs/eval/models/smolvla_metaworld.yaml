# smolvla on Meta-World: vanilla H=15; CARE tau=1.5, gamma=0.85, cap 15, H_init=1 (Appendix "Experiments on Meta-World").
model: smolvla
execution_length: 15
methods:
  vanilla: ["--n_action_steps=15"]
  care: ["--care.tau=1.5", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
