"""Console script ``bfr-qp`` (``bfr-qp compare``, ``bfr-qp benchmark``).

The commands live in the ``comparisons`` package (DESIGN sections 5-7), imported only
when the script runs so that the library itself does not depend on the harness.
"""

from __future__ import annotations

import sys


def main(argv: list[str] | None = None) -> int:
    """Run ``bfr-qp``; returns the exit status (2 for unknown names or bad options)."""
    from comparisons.cli import main as harness_main

    return harness_main(sys.argv[1:] if argv is None else argv)


if __name__ == "__main__":
    sys.exit(main())
