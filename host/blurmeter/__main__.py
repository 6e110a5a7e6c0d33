"""``python -m blurmeter`` is the ``blurmeter`` command."""

import sys

from .cli import main

sys.exit(main())
