"""Test support: the repository root, polling with a deadline, a loopback TCP client."""

from __future__ import annotations

import socket
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]


def wait_until(cond: Callable[[], bool], timeout: float = 5.0) -> bool:
    """Poll ``cond`` until true or ``timeout`` s pass (a deadline for slow CI, not a claim)."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.005)
    return cond()


def connect(port: int, timeout: float = 5.0) -> socket.socket:
    """A raw TCP client on 127.0.0.1 (what the authors' laptop program is), no Nagle delay."""
    sock = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock


def gaussian_log_q(actions: Any, u_ref: Any, sigma_v: float, sigma_omega: float) -> Any:
    """The paper's q(u|x) written out: a Gaussian around u_ref normalized over the actions
    (an independent computation for the pooling tests)."""
    import numpy as np

    lq = -0.5 * (((actions[:, 0] - u_ref[0]) / sigma_v) ** 2
                 + ((actions[:, 1] - u_ref[1]) / sigma_omega) ** 2)
    top = lq.max()
    return lq - top - np.log(np.sum(np.exp(lq - top)))
