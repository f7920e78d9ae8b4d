"""The operator console: the robot's camera and state in a browser (presentation only).

``create_app(system, token)`` builds the Starlette app; ``ConsoleServer(app, host, port)``
serves it with uvicorn in a background thread. Static assets live in ``static/``.
"""

from fepilot.console.app import create_app
from fepilot.console.server import ConsoleServer

__all__ = ["ConsoleServer", "create_app"]
