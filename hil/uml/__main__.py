"""``python -m hil.uml``: see hil.uml.cli."""

import sys

from hil.uml.cli import main

sys.exit(main())
