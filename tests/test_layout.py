"""The package layout: the README's table lists exactly the modules in the tree, and the
imports go only downwards (a module imports from its own sub-package and the rows
above it in the table), with no import cycle between modules."""

from __future__ import annotations

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "pyworkflow"


def readme_table():
    """[(sub-package or "" for the top level, [modules])] in the README's order."""
    text = (ROOT / "README.md").read_text()
    start = text.index("| sub-package | modules |")
    rows = []
    for line in text[start:].splitlines()[2:]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.strip("|").split("|")]
        pkg = "" if cells[0] == "(top level)" else cells[0].strip("`/")
        mods = re.findall(r"(?:^|, )`(\w+)`", cells[1])
        rows.append((pkg, mods))
    return rows


def tree_modules():
    out = set()
    for p in PKG.rglob("*.py"):
        rel = p.relative_to(PKG)
        if p.name == "__init__.py":
            continue
        pkg = rel.parts[0] if len(rel.parts) == 2 else ""
        assert len(rel.parts) <= 2, f"{rel}: one level of sub-packages"
        out.add((pkg, p.stem))
    return out


def test_readme_table_lists_the_tree():
    listed = {(pkg, m) for pkg, mods in readme_table() for m in mods}
    tree = tree_modules()
    assert listed - tree == set(), f"listed in the README but not in the tree: {sorted(listed - tree)}"
    assert tree - listed == set(), f"in the tree but not in the README's table: {sorted(tree - listed)}"
    for pkg in {p for p, _ in tree if p}:
        init = PKG / pkg / "__init__.py"
        assert init.exists() and ast.get_docstring(ast.parse(init.read_text())), f"{pkg}/ has no docstring"


def _imports(path, top_level_only=False):
    """Modules of pyworkflow imported by a file (dotted, e.g. 'pyworkflow.physics.kernel')."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    out = set()
    for n in nodes:
        if isinstance(n, ast.ImportFrom):
            assert n.level == 0, f"{path}: relative import (use 'from pyworkflow.<sub> import ...')"
            if n.module and n.module.split(".")[0] == "pyworkflow":
                out.add(n.module)
                for a in n.names:  # from pyworkflow.physics import kernel
                    if (PKG / Path(*n.module.split(".")[1:]) / f"{a.name}.py").exists():
                        out.add(f"{n.module}.{a.name}")
        elif isinstance(n, ast.Import):
            out |= {a.name for a in n.names if a.name.split(".")[0] == "pyworkflow"}
    return out


def _name(p):
    rel = p.relative_to(PKG).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(("pyworkflow",) + parts)


def test_imports_go_downwards_and_have_no_cycle():
    order = [pkg for pkg, _ in readme_table()]
    rank = {}
    for i, (pkg, mods) in enumerate(readme_table()):
        for m in mods:
            rank[f"pyworkflow.{pkg}.{m}" if pkg else f"pyworkflow.{m}"] = i
        if pkg:
            rank[f"pyworkflow.{pkg}"] = i
    rank["pyworkflow"] = -1  # the package itself (__version__)
    bad = []
    graph = {}
    for p in PKG.rglob("*.py"):
        me = _name(p)
        if me not in rank:
            continue
        for dep in _imports(p):
            r = rank.get(dep)
            assert r is not None, f"{me} imports {dep}, which is not in the layout table"
            if r > rank[me]:
                bad.append(f"{me} ({order[rank[me]] or 'top'}) imports {dep} ({order[r] or 'top'})")
        graph[me] = {d for d in _imports(p, top_level_only=True) if d in rank and d != me}
    assert not bad, "upward imports:\n" + "\n".join(sorted(bad))
    # no cycle among module-level imports (depth-first search)
    state = {}

    def visit(m, stack):
        state[m] = 1
        for d in graph.get(m, ()):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack + [m, d]))
            if not state.get(d):
                visit(d, stack + [m])
        state[m] = 2

    for m in graph:
        if not state.get(m):
            visit(m, [])
