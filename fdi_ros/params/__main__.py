"""``python -m fdi_ros.params [--write|--check] [docs/NODES.md]``: the generated parameter tables."""
import sys

from . import main

sys.exit(main())
