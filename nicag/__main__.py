"""`python -m nicag ...`: the same command line as the `nicag` console script."""

import sys

from nicag.cli.main import main

if __name__ == "__main__":
    sys.exit(main())
