"""``python -m comparisons``: run the comparison (see :mod:`comparisons.cli`)."""

import sys

from .cli import main_compare

if __name__ == "__main__":
    sys.exit(main_compare())
