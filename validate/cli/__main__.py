"""``python -m validate.cli`` runs the ``flywheel-bike`` command."""

import sys

from validate.cli import main

sys.exit(main())
