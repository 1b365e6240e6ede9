"""`python -m demdeck.cli`."""

import sys

from demdeck.cli import main

sys.exit(main())
