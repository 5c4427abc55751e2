"""``python -m tools.cli``: the ``yamabico`` command."""

import sys

from tools.cli.main import main

sys.exit(main())
