"""The operator console: a browser page and HTTP/WebSocket API served by the robot side."""
