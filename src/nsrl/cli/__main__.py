"""``python -m nsrl.cli ...`` is ``nsrl ...``."""

import sys

from nsrl.cli.main import main

sys.exit(main())
