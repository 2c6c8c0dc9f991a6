# LIBERO-spatial: 10 tasks; LeRobot's own per-suite episode length applies.
include: ../base.yaml
suite: libero_spatial
env:
  type: libero
  task: libero_spatial
