"""``python -m dexroll``: the same as the ``dexroll`` command."""

import sys

from dexroll.cli import main

sys.exit(main())
