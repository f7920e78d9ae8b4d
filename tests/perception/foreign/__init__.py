"""An independent renderer of Duckietown-like roads, for held-out evaluation of perception.

Nothing here comes from ``fepilot``'s simulator or perception (numpy and OpenCV only): its own
tile world (``world``), procedural textures (``texture``, ``background``), lens model and
calibration (``lens``), renderer (``render``), camera effects (``effects``), randomized world
configurations (``scenario``) and driving videos with ground truth (``video``). Used by
``benchmarks/eval_perception_foreign.py`` and tested in
``tests/perception/test_foreign_world.py``.
"""

from .scenario import CHOICES, FAMILIES, WorldConfig, make_config
from .video import ROBOT, TRUTH_COLUMNS, Scene, build_scene, drive, write_video, write_world
from .world import MAPS, RoadSpec, World

__all__ = ["CHOICES", "FAMILIES", "MAPS", "ROBOT", "TRUTH_COLUMNS", "RoadSpec", "Scene",
           "World", "WorldConfig", "build_scene", "drive", "make_config", "write_video",
           "write_world"]
