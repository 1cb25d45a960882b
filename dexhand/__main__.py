"""``python -m dexhand`` is the ``dexhand`` command."""

import sys

from dexhand.lerobot_ext.cli import main

sys.exit(main())
