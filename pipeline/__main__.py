"""``python -m histact``: the command line (:func:`histact.cli.main`)."""

import sys

from histact.cli import main

sys.exit(main())
