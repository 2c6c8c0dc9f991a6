# The paper's cost protocol (Sec. "Execution Length Selection and Computational Cost Analysis",
# Figure "Computational cost comparison"): "We evaluate 40 tasks with five initial conditions each,
# using one environment and the same H100 GPU across methods for each task group."
# - clean episodes only (no perturbation): the figure compares clean-run latency;
# - all four LIBERO suites in one env config, i.e. the 40 tasks;
# - 5 episodes per task and method: episode k starts from LIBERO initial state k (k = 0..4) with seed
#   1000 + k, so every method runs the same five initial conditions;
# - batch_size 1: one environment, so every chunk inference is a single env's (no sub-batch sharing);
# - policy_device cuda: the same GPU for every method. Run the methods of one model in one sweep (as
#   the run files here do) so they share the machine; --policy_device=cpu overrides it.
# What each cost number includes is stated with the report's cost table (README, "Cost protocol").
# Run files: cost/libero_<model>.yaml; rows go to their own output_dir, apart from robustness sweeps.
include: ../base.yaml
suite: libero_cost
perturbations: []
clean_episodes: 5
batch_size: 1
policy_device: cuda
output_dir: outputs/cost
env:
  type: libero
  task: libero_spatial,libero_object,libero_goal,libero_10
