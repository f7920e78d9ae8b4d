"""``python -m fepilot`` runs the command line."""

import sys

from fepilot.cli import main

sys.exit(main())
