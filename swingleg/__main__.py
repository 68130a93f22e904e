"""``python -m swingleg``: the same as the ``swingleg`` console script."""

import sys

from swingleg.main import main

if __name__ == "__main__":
    sys.exit(main())
