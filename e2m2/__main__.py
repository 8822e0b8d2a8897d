"""``python -m e2m2``: see :mod:`e2m2.launch.cli`."""

import sys

from e2m2.launch.cli import main

sys.exit(main())
