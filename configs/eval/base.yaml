# The paper's one-step perturbation protocol (Sec. "Robustness Evaluation to One-Step Perturbations"):
# every inference step of the vanilla policy is an intervention step, 10 episodes each, one corrupted
# inference per episode. Suite and model files include this one; a run file includes one of each.
# Suites narrow what differs per benchmark: LIBERO runs 50 clean episodes per task
# (suites/libero.yaml), Meta-World keeps 10 and the paper's three perturbations (suites/metaworld_mt50.yaml).
version: 1
perturbations: [blackout, overexposure, motion_blur, packet_loss, zero_fill, state_spike, random_state, data_loss]
duration: 1
episodes_per_step: 10
clean_episodes: 10
batch_size: 10
seed: 1000
output_dir: outputs/sweep
