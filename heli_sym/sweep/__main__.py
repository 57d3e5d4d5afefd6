"""``python -m heli_sym.sweep SWEEP.toml ...``: the same as ``heli-sym sweep``."""

import sys

from ..cli import main

sys.exit(main(["sweep", *sys.argv[1:]]))
