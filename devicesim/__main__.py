"""``python -m devicesim``: the same as the ``devicesim`` command."""

import sys

from .cli import main

sys.exit(main())
