"""The wire between operator and robot: TCP byte and JSON-line protocols, arbitration, timeouts."""
