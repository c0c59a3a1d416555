"""``python -m vaplan`` runs the command line."""

import sys

from vaplan.cli import main

sys.exit(main())
