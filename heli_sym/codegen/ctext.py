"""The C text of the kernels: the files in ``templates/kernels/``, loaded once and filled in.

A template is C with placeholders in :class:`string.Template` form, ``$name`` (or ``${name}``
before a letter, digit or underscore); C itself never uses ``$``. A file:

- may begin with lines starting with ``//``: the template's documentation (what it is, its
  placeholders), dropped on loading; everything after them is the C text, byte for byte;
- gets every placeholder filled (a missing one is a ``KeyError``, not silently left in the C);
- receives each value without its final line break, so that a placeholder alone on its line
  stands for a block of lines (another template's text, generated loops) and the template shows
  the line breaks the generated C has.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path
from string import Template

TEMPLATES = Path(__file__).parent / "templates"
KERNELS = TEMPLATES / "kernels"


@lru_cache(maxsize=None)
def _template(name: str) -> Template:
    lines = (KERNELS / name).read_text(encoding="utf-8").splitlines(keepends=True)
    doc = next((k for k, line in enumerate(lines) if not line.startswith("//")), len(lines))
    return Template("".join(lines[doc:]))


def fill(name: str, **values) -> str:
    """The C text of template ``name`` (a file in templates/kernels/) with its placeholders set."""
    return _template(name).substitute({k: str(v).removesuffix("\n") for k, v in values.items()})
