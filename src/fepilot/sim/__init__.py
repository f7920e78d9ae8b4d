"""The simulated testbed: track geometry, vehicle, onboard camera and the Gymnasium environment."""
