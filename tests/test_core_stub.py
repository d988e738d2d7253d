"""The shipped type stub python/padpose/_core.pyi declares what the compiled core really has."""
import ast
import importlib.util
import inspect
from pathlib import Path

import pytest

from padpose import _core

ROOT = Path(__file__).resolve().parents[1]
STUB = ROOT / "python" / "padpose" / "_core.pyi"


def _stub_tree():
    return ast.parse(STUB.read_text())


def test_stub_declares_every_public_name_and_member():
    tree = _stub_tree()
    top = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    public = {n for n in dir(_core) if not n.startswith("_")}
    missing = sorted(public - top)
    extra = sorted(top - public)
    assert not missing, f"in _core but not in the stub (run tools/make_stub.py): {missing}"
    assert not extra, f"in the stub but not in _core: {extra}"
    classes = {n.name: n for n in tree.body if isinstance(n, ast.ClassDef)}
    n_members = 0
    for name, node in classes.items():
        declared = {m.name for m in node.body if isinstance(m, ast.FunctionDef)} | \
                   {m.target.id for m in node.body if isinstance(m, ast.AnnAssign)}
        cls = getattr(_core, name)
        real = {a for a, v in vars(cls).items() if not a.startswith("_") and (isinstance(v, property) or callable(v))}
        if hasattr(cls, "__members__"):
            real = set(cls.__members__) | {"value"}
        gap = sorted(real - declared)
        assert not gap, f"{name}: members missing from the stub: {gap}"
        n_members += len(real)
    assert n_members > 100  # the core's API is not empty


def test_stub_is_what_the_generator_writes_from_this_build():
    spec = importlib.util.spec_from_file_location("make_stub", ROOT / "tools" / "make_stub.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    if "List[" not in (inspect.getdoc(_core.detect_corners_sharp) or "") + (inspect.getdoc(_core.Camera.project) or ""):
        pytest.skip("this pybind11 spells signatures differently from bookworm's 2.10 the stub was written with")
    assert mod.make_stub(_core) == STUB.read_text(), "stub out of date: run tools/make_stub.py"
