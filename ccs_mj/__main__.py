"""``python -m ccs_mj`` = the ``ccs-mj`` command."""

import sys

from ccs_mj.cli.entry import main

sys.exit(main())
