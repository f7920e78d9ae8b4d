"""The lane-following rover: kinematics, learned model, cost, grid, preferences, presets."""

from fepilot.rover.preferences import Preference

__all__ = ["Preference"]
