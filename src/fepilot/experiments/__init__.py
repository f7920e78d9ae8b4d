"""The paper's experiments: straight lane and full lap runs, metrics and figures."""
