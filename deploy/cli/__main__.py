"""``python -m dgmem.cli``: the same as the ``dgmem`` console script."""

import sys

from dgmem.cli import main

sys.exit(main())
