"""``python -m jaxgen``: the command-line interface (see ``jaxgen.cli``)."""

import sys

from jaxgen.cli import main

if __name__ == "__main__":
    sys.exit(main())
