# xvla on LIBERO: vanilla executes H=15 (the paper's best clean H); CARE uses tau=1.0, gamma=0.85, cap 15, H_init=1.
#
# env.control_mode: absolute. LeRobot 0.6.1 post-processes X-VLA's actions on LIBERO with
# XVLARotation6DToAxisAngleProcessorStep (lerobot/policies/xvla/processor_xvla.py), which emits absolute
# end-effector targets, and LeRobot's X-VLA docs evaluate lerobot/xvla-libero with
# --env.control_mode=absolute. LIBERO's default, relative, would read those targets as deltas.
#
# State perturbations act on X-VLA's own 20-dim state (position, 6D rotation, gripper slot, padding),
# see lerobot_care.perturbations.bounds.xvla_libero_state_bounds.
model: xvla
execution_length: 15
env:
  control_mode: absolute
methods:
  vanilla: ["--n_action_steps=15"]
  care: ["--care.tau=1.0", "--care.gamma=0.85", "--care.max_length=15", "--care.init_length=1"]
