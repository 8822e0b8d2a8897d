"""``python -m e2m2``: see :mod:`e2m2.cli`."""

import sys

from e2m2.cli import main

sys.exit(main())
