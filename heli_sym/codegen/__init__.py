"""The closed loop generated into self-contained C, compiled once and cached by content hash."""

from .generator import *  # noqa: F401,F403
from .generator import build_library, cache_dir, generate, source_hash  # noqa: F401
from .generator import _closed_loop, _sha256_file  # noqa: F401
