"""``python -m puppetcap``."""

import sys

from puppetcap.cli import main

sys.exit(main())
