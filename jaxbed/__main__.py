"""`python -m jaxbed` is the `jaxbed` command."""

import sys

from jaxbed.cli import main

sys.exit(main())
