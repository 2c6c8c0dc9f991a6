"""Thin CARE subclasses of LeRobot policies, one configuration/modeling/processor triple per type."""
