"""``python -m ccs_mj.sweep SWEEP ...``: the sweep command without the main CLI."""

import sys

from ccs_mj.sweep.cli import main

sys.exit(main())
