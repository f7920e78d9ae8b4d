"""Where the test data that no package ships lives: ``shared/`` beside the repository."""

from __future__ import annotations

import os
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def shared_dir() -> Path:
    """``$FEPILOT_SHARED``, else ``../shared`` beside the repository, else ``/work/shared``."""
    for candidate in (os.environ.get("FEPILOT_SHARED"), REPO.parent / "shared", "/work/shared"):
        if candidate and Path(candidate).is_dir():
            return Path(candidate)
    raise FileNotFoundError("shared/ (hand photos, duckietown_msgs) not found beside the repo")
