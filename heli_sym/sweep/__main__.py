"""``python -m heli_sym.sweep SWEEP.toml ...``: the same as ``heli-sym sweep``."""

import sys

from .core import main

sys.exit(main())
