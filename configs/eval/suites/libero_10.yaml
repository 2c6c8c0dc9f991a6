# LIBERO-10: 10 tasks; LeRobot's own per-suite episode length applies.
include: ../base.yaml
suite: libero_10
env:
  type: libero
  task: libero_10
