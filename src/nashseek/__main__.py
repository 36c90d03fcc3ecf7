"""``python -m nashseek``: the same as the ``nashseek`` command."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
