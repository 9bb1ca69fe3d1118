"""``python -m handbridge`` runs the CLI."""

import sys

from handbridge.cli import main

sys.exit(main())
