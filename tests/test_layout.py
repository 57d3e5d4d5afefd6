"""The package's layout: imports go one way (no cycles between modules, and a package imports
only from its own or lower layers, docs/architecture.md), and the public API's examples run."""

from __future__ import annotations

import ast
import doctest
import importlib
from pathlib import Path

import pytest

PKG = Path(__file__).resolve().parents[1] / "heli_sym"

# lowest first; a module may import from its own layer or a lower one
LAYERS = (("errors", "io", "version", "configs"), ("model",), ("control",), ("config",), ("integrator",), ("codegen",),
          ("sim",), ("knowledge",), ("learning",), ("embedded",), ("sweep",), ("reports",), ("api", "__init__"), ("cli",))
ENTRY_POINTS = ("__main__",)  # `python -m ...` files: above everything


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    """heli_sym modules imported anywhere in the file (module level or inside functions)."""
    me = _module_name(path)
    pkg = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("heli_sym")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if not mod.startswith("heli_sym"):
                continue
            for a in node.names:  # `from .pkg import module` imports the module
                sub = f"{mod}.{a.name}"
                out.add(sub if _exists(sub) else mod)
    return {m for m in out if m != me}


def _exists(mod: str) -> bool:
    p = PKG.parent.joinpath(*mod.split("."))
    return p.with_suffix(".py").is_file() or (p / "__init__.py").is_file()


def _graph() -> dict[str, set[str]]:
    return {_module_name(p): _imports(p) for p in PKG.rglob("*.py") if p.stem not in ENTRY_POINTS}


def _layer(mod: str) -> int:
    parts = mod.split(".")
    top = parts[1] if len(parts) > 1 else "__init__"
    for i, names in enumerate(LAYERS):
        if top in names:
            return i
    raise AssertionError(f"{mod}: not in any layer of tests/test_layout.py (add it, and to docs/architecture.md)")


def test_packages_import_only_from_their_own_or_lower_layers():
    bad = [f"{m} imports {d}" for m, deps in _graph().items() for d in deps
           if _layer(d) > _layer(m) and not d == "heli_sym"]
    bad += [f"{m} imports the package root" for m, deps in _graph().items() if "heli_sym" in deps and m != "heli_sym"]
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))


def test_no_import_cycles_between_modules():
    g = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str):
        state[m] = 1
        stack.append(m)
        for d in sorted(g.get(m, ())):
            if d not in g:
                continue
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(g):
        if m not in state:
            visit(m)


def test_the_checker_sees_a_cycle_and_an_upward_import(tmp_path, monkeypatch):
    """The two checks above must be able to fail: a fake package with both defects."""
    fake = tmp_path / "heli_sym"
    (fake / "model").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "model" / "__init__.py").write_text("")
    (fake / "model" / "a.py").write_text("from . import b\nfrom ..sim import run\n")
    (fake / "model" / "b.py").write_text("def f():\n    from .a import x\n")
    (fake / "sim").mkdir()
    (fake / "sim" / "__init__.py").write_text("")
    (fake / "sim" / "run.py").write_text("")
    monkeypatch.setattr(__import__(__name__), "PKG", fake)
    with pytest.raises(AssertionError, match="upward imports"):
        test_packages_import_only_from_their_own_or_lower_layers()
    with pytest.raises(AssertionError, match="import cycle: heli_sym.model.a -> heli_sym.model.b -> heli_sym.model.a"):
        test_no_import_cycles_between_modules()


# --- the public API ---------------------------------------------------------------------------
def test_public_api_is_exported_with_docstrings():
    import heli_sym

    for name in heli_sym.__all__:
        obj = getattr(heli_sym, name)
        if name == "__version__":
            continue
        doc = obj.__doc__ or ""
        assert len(doc) > 80, f"heli_sym.{name}: no real docstring"
        if callable(obj) and not isinstance(obj, type):
            for section in ("Parameters", "Returns", "Examples"):
                assert section in doc, f"heli_sym.{name}: docstring has no {section} section"
        assert ">>>" in doc, f"heli_sym.{name}: no example"


def _api_modules() -> list[str]:
    import heli_sym

    mods = {"heli_sym"} | {getattr(heli_sym, n).__module__ for n in heli_sym.__all__ if n != "__version__"}
    return sorted(mods)


@pytest.mark.parametrize("module", _api_modules())
def test_docstring_examples_run(module):
    """The Examples sections of the public API (numpy backend only: no compiler needed)."""
    res = doctest.testmod(importlib.import_module(module), optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE)
    assert res.failed == 0, f"{res.failed} of {res.attempted} doctest examples failed in {module}"
