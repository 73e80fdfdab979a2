"""Allow ``python -m flowmot``."""

import sys

from flowmot.cli import main

sys.exit(main())
