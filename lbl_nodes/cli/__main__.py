"""Room: the command line. ``python -m lbl_nodes.cli COMMAND ...`` is ``lbl COMMAND ...``."""

import sys

from lbl_nodes.cli import main

sys.exit(main())
