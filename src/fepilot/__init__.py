"""fepilot: interaction regulation from human feedback by free-energy minimization.

The integrated policy pi*(u|x) ∝ q(u|x) exp(-l~(x, u)) of Diaz Monfort, Tomaselli,
Richardson and Russo, with the lane-following rover of their experiments.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"
__all__ = ["Controller", "__version__"]

if TYPE_CHECKING:
    from fepilot.rover.controller import Controller


def __getattr__(name: str) -> Any:
    # Lazy so that ``import fepilot`` stays cheap for the command line.
    if name == "Controller":
        from fepilot.rover.controller import Controller

        return Controller
    raise AttributeError(f"module 'fepilot' has no attribute {name!r}")
