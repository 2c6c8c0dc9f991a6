# LIBERO-object: 10 tasks; LeRobot's own per-suite episode length applies. Shared LIBERO settings
# (50 clean episodes per task) are in libero.yaml.
include: libero.yaml
suite: libero_object
env:
  task: libero_object
