# LIBERO-goal: 10 tasks; LeRobot's own per-suite episode length applies. Shared LIBERO settings
# (50 clean episodes per task) are in libero.yaml.
include: libero.yaml
suite: libero_goal
env:
  task: libero_goal
