#!/usr/bin/env python3
"""Writes docs/reference/python.md, the Python API reference of the ``ibuvs`` package, from its
docstrings and type hints: read statically (``ast``) from the package's sources and from the
type stubs of its extension module (``_ibuvs.pyi``), so that it needs neither the built package
nor any dependency, and cannot drift from the code.

Usage: python3 scripts/docs/python_ref.py           # rewrite the page
       python3 scripts/docs/python_ref.py --check   # exit 1 if the page is stale (CI)
"""

from __future__ import annotations

import argparse
import ast
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PKG = ROOT / "crates" / "python" / "python" / "ibuvs"
OUT = ROOT / "docs" / "reference" / "python.md"

#: (module name, source file): the public modules, in reading order. The extension module's
#: classes are documented under ``ibuvs`` (which re-exports them) from its stubs.
MODULES = [
    ("ibuvs", "__init__.py"),
    ("ibuvs (extension module classes, from `_ibuvs.pyi`)", "_ibuvs.pyi"),
    ("ibuvs.gym", "gym.py"),
    ("ibuvs.benchmark", "benchmark.py"),
    ("ibuvs.sweep", "sweep.py"),
    ("ibuvs.tune", "tune.py"),
    ("ibuvs.table5_search", "table5_search.py"),
    ("ibuvs.tasks", "tasks.py"),
]


def public(name: str) -> bool:
    return not name.startswith("_") or name == "__init__"


def doc(node: ast.AST) -> str:
    """A docstring, less the project's internal tracker references ("(issue 20)")."""
    d = ast.get_docstring(node, clean=True)
    return re.sub(r" \(issue \d+\)", "", d).strip() if d else ""


def block(d: str) -> list[str]:
    """A docstring as Markdown: as it is when it is prose, in a text block when its layout
    (indented argument lists, aligned formulas) carries meaning."""
    if not d:
        return []
    if any(line.startswith(" ") for line in d.split("\n")):
        return ["```text", d, "```", ""]
    return [d, ""]


def signature(fn: ast.FunctionDef | ast.AsyncFunctionDef, drop_self: bool) -> str:
    args = fn.args
    if drop_self and args.args and args.args[0].arg in ("self", "cls"):
        args = ast.arguments(
            posonlyargs=args.posonlyargs, args=args.args[1:], vararg=args.vararg,
            kwonlyargs=args.kwonlyargs, kw_defaults=args.kw_defaults, kwarg=args.kwarg,
            defaults=args.defaults[-len(args.args[1:]):] if args.args[1:] and args.defaults else [],
        )
    ret = f" -> {ast.unparse(fn.returns)}" if fn.returns is not None else ""
    return f"({ast.unparse(args)}){ret}"


def all_names(tree: ast.Module) -> list[str] | None:
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return [ast.literal_eval(e) for e in node.value.elts]  # type: ignore[attr-defined]
    return None


def is_property(fn: ast.FunctionDef) -> bool:
    return any(isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list)


def render_function(fn, heading: str, name: str, method: bool) -> list[str]:
    prefix = "async def " if isinstance(fn, ast.AsyncFunctionDef) else ""
    out = [f"{heading} `{name}`", "", "```python", f"{prefix}{name}{signature(fn, method)}", "```", ""]
    return out + block(doc(fn))


def render_class(cls: ast.ClassDef, heading: str) -> list[str]:
    bases = ", ".join(ast.unparse(b) for b in cls.bases)
    out = [f"{heading} class `{cls.name}`" + (f"({bases})" if bases else ""), ""]
    out += block(doc(cls))
    sub = heading + "#"
    props = []
    for node in cls.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and public(node.name):
            if is_property(node):
                ret = f": {ast.unparse(node.returns)}" if node.returns is not None else ""
                props.append(f"- `{node.name}{ret}`: " + " ".join(doc(node).split()))
            else:
                out += render_function(node, sub, f"{cls.name}.{node.name}", method=True)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and public(node.target.id):
            props.append(f"- `{node.target.id}: {ast.unparse(node.annotation)}`")
    if props:
        out += [f"{sub} Attributes of `{cls.name}`", "", *props, ""]
    return out


def render_module(title: str, path: Path) -> list[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out = [f"## {title}", ""]
    out += block(doc(tree))
    names = all_names(tree)
    for node in tree.body:
        name = getattr(node, "name", None)
        if name is None or not public(name) or name == "__init__":
            continue
        if names is not None and name not in names:
            continue
        if isinstance(node, ast.ClassDef):
            out += render_class(node, "###")
        elif isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out += render_function(node, "###", name, method=False)
    return out


def page() -> str:
    lines = [
        "# Python API",
        "",
        "<!-- Generated by `python3 scripts/docs/python_ref.py` from the package's docstrings and",
        "type hints (crates/python/python/ibuvs/, with the extension module's stubs _ibuvs.pyi); do",
        "not edit. CI fails when it is stale (`--check`). -->",
        "",
        "The `ibuvs` package: `python3 -m pip install ./crates/python` ([Python](../guides/python.md)).",
        "Every public module, class and function, with its signature and docstring.",
        "",
    ]
    for title, file in MODULES:
        lines += render_module(title, PKG / file)
    text = "\n".join(lines).rstrip() + "\n"
    return text


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if docs/reference/python.md is stale")
    args = ap.parse_args()
    text = page()
    if args.check:
        if OUT.read_text() != text:
            print(f"{OUT.relative_to(ROOT)} is stale: rewrite it with `python3 scripts/docs/python_ref.py`", file=sys.stderr)
            return 1
        print(f"{OUT.relative_to(ROOT)} is current")
        return 0
    OUT.write_text(text)
    print(f"wrote {OUT.relative_to(ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
