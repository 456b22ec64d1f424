"""``python -m service.cli``: the ``prrs`` command line."""

import sys

from service.cli import main

sys.exit(main())
