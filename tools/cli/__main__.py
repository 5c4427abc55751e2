"""``python -m tools.cli``: the ``yamabico`` command."""

import sys

from .main import main

sys.exit(main())
