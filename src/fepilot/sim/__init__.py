"""The simulated testbed: track geometry, vehicle, onboard camera and the Gymnasium environment.

Randomized worlds for robustness tests (mats, cameras, rooms, per-frame effects) are in
``fepilot.sim.randomize``; continuous driving sequences with ground truth in
``fepilot.sim.sequence``.

Importing this package registers ``fepilot/LaneFollowing-v0`` with Gymnasium (by entry-point
string: the environment module itself is imported only by ``gymnasium.make``).
"""

from __future__ import annotations

ENV_ID = "fepilot/LaneFollowing-v0"


def _register() -> None:
    try:
        from gymnasium.envs.registration import register, registry
    except ModuleNotFoundError:  # pragma: no cover - gymnasium is a dependency
        return
    if ENV_ID not in registry:
        register(id=ENV_ID, entry_point="fepilot.sim.env:LaneFollowingEnv",
                 max_episode_steps=None)


_register()
