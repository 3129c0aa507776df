"""``python -m ose_marl``: the ``ose-marl`` command line."""

import sys

from ose_marl.cli import main

if __name__ == "__main__":  # not when a spawned worker process imports this module
    sys.exit(main())
