# Meta-World MT50 (all 50 tasks), 300 env steps per episode (paper, Appendix "Experiments on Meta-World").
include: ../base.yaml
suite: metaworld_mt50
max_episode_steps: 300
env:
  type: metaworld
  task: easy,medium,hard,very_hard
