"""``python3 -m mjtraj …`` is the ``mjtraj`` command."""

import sys

from mjtraj.cli import main

sys.exit(main())
