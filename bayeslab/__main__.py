"""`python -m bayeslab`: the `bayeslab` command."""

import sys

from bayeslab.cli import main

sys.exit(main())
