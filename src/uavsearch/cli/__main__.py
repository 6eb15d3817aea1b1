"""`python -m uavsearch.cli`: the `uavsearch` command."""

import sys

from uavsearch.cli.app import main

sys.exit(main())
