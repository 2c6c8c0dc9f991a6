# LIBERO-object: 10 tasks; LeRobot's own per-suite episode length applies.
include: ../base.yaml
suite: libero_object
env:
  type: libero
  task: libero_object
