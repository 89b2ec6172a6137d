"""``python -m hybridtraj.cli``: the ``hybridtraj`` command."""

import sys

from ._main import main

sys.exit(main())
