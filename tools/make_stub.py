#!/usr/bin/env python3
"""Writes the type stub of the compiled core, `python/padpose/_core.pyi`, from the built module.

    PYTHONPATH=build/python .venv/bin/python tools/make_stub.py [--out python/padpose/_core.pyi] [--check]

pybind11 puts each function's signature on the first line(s) of its docstring
(`name(a: T, b: U = ...) -> R`, numbered for overloads); this reads them, maps pybind11's type
names to Python's (`handle` for images -> numpy.ndarray, `List[float[3]]` -> Sequence[float], ...),
and writes classes, enums, properties and functions with their one-line docs. `--check` exits 1
when the stub on disk differs from what the built module gives (tests/test_core_stub.py runs it).
"""
from __future__ import annotations

import argparse
import inspect
import re
import sys
from pathlib import Path

HEADER = '''"""Type stub of padpose._core, the C++ core (written by tools/make_stub.py from the built module)."""
from __future__ import annotations

from typing import Any, ClassVar, Sequence, overload

import numpy
import numpy.typing

'''

_TYPES = [
    (re.compile(r"\bpadpose\._core\."), ""),
    (re.compile(r"numpy\.ndarray\[[^\]]*\]"), "numpy.typing.NDArray[Any]"),
    (re.compile(r"\bhandle\b"), "numpy.typing.ArrayLike"),
    (re.compile(r"\bList\[float\[\d+\]\[\d+\]\]"), "Sequence[Sequence[float]]"),
    (re.compile(r"\bList\[float\[\d+\]\]"), "Sequence[float]"),
    (re.compile(r"\bList\[List\[float\[\d+\]\]\]"), "Sequence[Sequence[float]]"),
    (re.compile(r"\bList\["), "list["),
    (re.compile(r"\bTuple\["), "tuple["),
    (re.compile(r"\bDict\["), "dict["),
    (re.compile(r"\bOptional\[([^\[\]]+)\]"), r"\1 | None"),
    (re.compile(r"\bbuffer\b"), "bytes"),
]


def _py_type(t: str) -> str:
    t = t.strip()
    for rx, rep in _TYPES:
        t = rx.sub(rep, t)
    # Fixed-size arrays that survived (e.g. float[3] inside a list) read as a sequence of floats.
    t = re.sub(r"\bfloat\[\d+\]", "Sequence[float]", t)
    return t


def _split_args(s: str) -> list[str]:
    out, depth, cur = [], 0, ""
    for ch in s:
        if ch in "[(<":
            depth += 1
        elif ch in "])>":
            depth -= 1
        if ch == "," and depth == 0:
            out.append(cur)
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur)
    return [a.strip() for a in out]


def _args(argstr: str) -> str:
    parts = []
    for a in _split_args(argstr):
        if a in ("*", "/") or a.startswith("*"):
            parts.append(a)
            continue
        name, _, rest = a.partition(":")
        typ, eq, default = rest.partition("=")
        if not rest:
            parts.append(name.strip())
            continue
        if name.strip() == "self":
            parts.append("self")
            continue
        d = " = ..." if eq else ""
        parts.append(f"{name.strip()}: {_py_type(typ)}{d}")
    # A default before a required parameter is legal in pybind11 but not in Python: drop it.
    for i in range(len(parts) - 1, -1, -1):
        if not parts[i].endswith(" = ...") and parts[i] not in ("self", "*", "/"):
            for j in range(i):
                parts[j] = parts[j].removesuffix(" = ...")
            break
    return ", ".join(parts)


_SIG = re.compile(r"^(?:\d+\.\s*)?(\w*)\((.*)\)\s*->\s*(.+)$")


def _signatures(obj) -> tuple[list[tuple[str, str]], str]:
    """[(args, return)], one per overload, and the first line of prose from the docstring."""
    doc = inspect.getdoc(obj) or ""
    sigs, prose = [], ""
    for line in doc.splitlines():
        m = _SIG.match(line.strip())
        if m:
            sigs.append((_args(m.group(2)), _py_type(m.group(3))))
        elif line.strip() and not prose and not line.strip().startswith("Overloaded"):
            prose = line.strip()
    return sigs, prose


def _def(name: str, obj, indent: str, static: bool = False) -> list[str]:
    sigs, prose = _signatures(obj)
    if not sigs and name == "__init__":
        return []  # no constructor bound: made by the core only
    if not sigs:
        return [f"{indent}def {name}(*args: Any, **kwargs: Any) -> Any: ..."]
    lines = []
    for args, ret in sigs:
        if len(sigs) > 1:
            lines.append(f"{indent}@overload")
        if static:
            lines.append(f"{indent}@staticmethod")
        body = f'\n{indent}    """{prose}"""' if prose and len(sigs) == 1 else " ..."
        if body != " ...":
            lines.append(f"{indent}def {name}({args}) -> {ret}:{body}")
        else:
            lines.append(f"{indent}def {name}({args}) -> {ret}: ...")
    return lines


def _is_enum(cls) -> bool:
    return hasattr(cls, "__members__") and hasattr(cls, "value")


def _class(name: str, cls) -> list[str]:
    lines = [f"class {name}:"]
    if cls.__doc__ and not _is_enum(cls):
        lines.append(f'    """{inspect.getdoc(cls).splitlines()[0]}"""')
    if _is_enum(cls):
        for m in cls.__members__:
            lines.append(f"    {m}: ClassVar[{name}]")
        lines.append("    value: int")
        lines.append("    def __init__(self, value: int) -> None: ...")
        lines.append("    def __int__(self) -> int: ...")
        return lines + [""]
    for attr, val in sorted(vars(cls).items(), key=lambda kv: (kv[0] != "__init__", kv[0])):
        if attr.startswith("_") and attr not in ("__init__", "__repr__", "__eq__", "__call__", "__len__"):
            continue
        if isinstance(val, property):
            sigs, prose = _signatures(val.fget) if val.fget else ([], "")
            typ = sigs[0][1] if sigs else "Any"
            if val.fset is None:
                lines.append("    @property")
                lines.append(f"    def {attr}(self) -> {typ}: ...")
            else:
                lines.append(f"    {attr}: {typ}")
        elif isinstance(val, staticmethod) or type(val).__name__ == "builtin_function_or_method":
            lines.extend(_def(attr, getattr(cls, attr), "    ", static=True))
        elif callable(val):
            lines.extend(_def(attr, val, "    "))
    return lines + [""]


def make_stub(mod) -> str:
    out = [HEADER]
    names = sorted(n for n in dir(mod) if not n.startswith("_"))
    classes = [n for n in names if inspect.isclass(getattr(mod, n))]
    for n in classes:
        out.extend(_class(n, getattr(mod, n)))
        out.append("")
    for n in names:
        if n in classes:
            continue
        obj = getattr(mod, n)
        if callable(obj):
            out.extend(_def(n, obj, ""))
            out.append("")
        else:
            out.append(f"{n}: {type(obj).__name__}")
    text = "\n".join(out).rstrip() + "\n"
    return re.sub(r"\n{3,}", "\n\n\n", text)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 epilog="Example: PYTHONPATH=build/python .venv/bin/python tools/make_stub.py --check")
    ap.add_argument("--out", default=str(Path(__file__).resolve().parents[1] / "python" / "padpose" / "_core.pyi"))
    ap.add_argument("--check", action="store_true", help="exit 1 if the stub on disk is out of date")
    a = ap.parse_args(argv)
    from padpose import _core

    text = make_stub(_core)
    out = Path(a.out)
    if a.check:
        old = out.read_text() if out.is_file() else ""
        if old != text:
            print(f"{out} is out of date: run tools/make_stub.py", file=sys.stderr)
            return 1
        print(f"{out} is up to date ({text.count(chr(10))} lines)")
        return 0
    out.write_text(text)
    print(f"wrote {out} ({text.count(chr(10))} lines)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
