import sys

from o2o_select.cli import main

sys.exit(main())
