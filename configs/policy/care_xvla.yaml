# CARE preset for xvla with the paper's hyperparameters (Appendix "Proposed Method Implementation").
# Use: lerobot-eval --config_path=configs/policy/care_xvla.yaml --policy.path=<checkpoint dir or Hub id> --env.type=...
# Any --policy.care.* flag given on the command line overrides the values here.
policy:
  path: REPLACE_WITH_CHECKPOINT  # always pass --policy.path=<checkpoint dir or Hub id>
  care:
    tau: 1.0
    gamma: 0.85
    max_length: 15
    init_length: 1
    eps: 1.0e-06
