"""`python -m frictionjax`: the same command line as the `frictionjax` script."""

import sys

from .cli.main import main

sys.exit(main())
