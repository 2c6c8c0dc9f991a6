# LIBERO-goal: 10 tasks; LeRobot's own per-suite episode length applies.
include: ../base.yaml
suite: libero_goal
env:
  type: libero
  task: libero_goal
