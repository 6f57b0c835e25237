"""``python -m ctc_gym reproduce ...``."""

import sys

from .cli import main

sys.exit(main())
