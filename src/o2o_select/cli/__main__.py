"""``python -m o2o_select.cli``: the ``o2o`` command."""

import sys

from o2o_select.cli import main

sys.exit(main())
