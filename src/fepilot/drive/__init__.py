"""The one drive loop shared by the experiments, the live system and the ROS node.

- :mod:`fepilot.drive.config`: the safety rules (:class:`DriveConfig`, :class:`SafeReaction`);
- :mod:`fepilot.drive.loop`: :class:`DriveLoop`, pose and preference in, a command per period
  out, learning of the environment model, CSV/MCAP recording;
- :mod:`fepilot.drive.simulated`: the simulated world as pose source and actuator.
"""

from fepilot.drive.config import DriveConfig, SafeReaction
from fepilot.drive.loop import DriveLoop, ScheduledPreferences, Step

__all__ = ["DriveConfig", "DriveLoop", "SafeReaction", "ScheduledPreferences", "Step"]
