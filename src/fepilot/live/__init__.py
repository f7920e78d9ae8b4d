"""The live system: the simulated rover, the controller and the operator link in real time.

``LiveSystem(LiveConfig(...)).start()`` runs the control loop at 5 Hz (deadline-scheduled),
the onboard camera stream and the TCP link; ``fepilot serve`` adds the web console.
"""

from fepilot.live.config import LiveConfig, is_loopback
from fepilot.live.system import LIVE_COLUMNS, LiveSystem

__all__ = ["LIVE_COLUMNS", "LiveConfig", "LiveSystem", "is_loopback"]
