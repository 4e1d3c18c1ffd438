"""``python -m dphil`` runs the CLI."""

import sys

from dphil.cli.main import main

sys.exit(main())
