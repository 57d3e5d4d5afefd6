"""The named configurations: the TOML files of this directory, ``default`` first."""

from pathlib import Path

DIR = Path(__file__).parent


def names() -> tuple[str, ...]:
    """The names ``load_config`` takes besides a file: ``default`` and the others, sorted."""
    rest = sorted(p.stem for p in DIR.glob("*.toml") if p.stem != "default")
    return ("default", *rest)
