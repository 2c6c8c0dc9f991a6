# What the four LIBERO suites share; each suite file includes this one and names its task.
#
# clean_episodes: 50. The paper's LIBERO clean success rates (e.g. 70.9, 97.4, 82.6 over 40 tasks)
# are not reachable with 10 clean episodes per task, which give multiples of 100 / (10 x 40) = 0.25
# points; they are multiples of 100 / (50 x 40) = 0.05, i.e. LIBERO's standard 50 episodes per task
# (one per initial state in LIBERO's init-state files). Episode k starts from initial state k, so the
# clean runs cover the 50 standard initial conditions. The perturbed cells keep 10 episodes per
# intervention step (paper, Sec. "Evaluation Protocol"; base.yaml).
include: ../base.yaml
clean_episodes: 50
env:
  type: libero
