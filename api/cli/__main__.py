"""``python -m api.cli``: the ``roadheader`` command."""

import sys

from api.cli import main

sys.exit(main())
