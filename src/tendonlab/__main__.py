"""``python -m tendonlab``: the same as the ``tendonlab`` command."""

import sys

from tendonlab.cli import main

sys.exit(main())
