import lerobot_care  # noqa: F401  (LeRobot imports `lerobot_policy_*` plugins by distribution name)
