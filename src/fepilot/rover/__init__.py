"""The lane-following rover: kinematics, learned model, cost, grid, preferences, presets."""
