"""``python -m dphil`` runs the CLI."""

import sys

from dphil.cli.main import console_main

sys.exit(console_main())
