# Meta-World MT50 (all 50 tasks), 300 env steps per episode (paper, Appendix "Experiments on Meta-World").
#
# clean_episodes stays at base.yaml's 10: "We evaluate 10 episodes per task for the clean condition
# and each perturbation position" (same appendix), and the paper's Meta-World clean SRs (71.6, 62.0,
# 49.4 over 50 tasks) are multiples of 100 / (10 x 50) = 0.2.
#
# perturbations: the three of the paper's Meta-World table (tab:metaworld_robustness: Blur, Random
# state, Data loss). To run all eight, add options/all_perturbations.yaml after this suite in a run
# file's include list (e.g. include: [suites/metaworld_mt50.yaml, models/pi05_metaworld.yaml,
# options/all_perturbations.yaml]) or pass
# --perturbations=[blackout,overexposure,motion_blur,packet_loss,zero_fill,state_spike,random_state,data_loss].
include: ../base.yaml
suite: metaworld_mt50
max_episode_steps: 300
perturbations: [motion_blur, random_state, data_loss]
env:
  type: metaworld
  task: easy,medium,hard,very_hard
