"""``python -m lanegame.cli``: the ``lanegame`` command."""

import sys

from . import main

sys.exit(main())
