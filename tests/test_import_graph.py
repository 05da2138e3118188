"""The product's import graph: no circle, and the rings kept (issue 24).

``gcs`` sits above ``autopilot_bridge`` and ``sitl``; ``autopilot_bridge`` imports neither
``gcs`` nor ``sitl``, and ``sitl`` imports neither ``gcs`` nor ``autopilot_bridge``. No two
modules of the product import each other, directly or round a longer loop.

The graph is read from the source with :mod:`ast`, not by importing it: every ``import`` and
``from ... import`` anywhere in a file counts, at the top, inside a function, or under
``if TYPE_CHECKING:`` (a type-only import makes a circle of the design all the same). The files
are discovered, so the test follows packages as they move.

Edges:

- ``import a.b.c`` and ``from a.b.c import X`` are an edge to ``a.b.c`` (``a/b/c.py`` or
  ``a/b/c/__init__.py``); relative imports are resolved against the importing file's package.
- ``from a.b import c`` is an edge to ``a.b.c`` when that is a module, else to ``a.b`` (the
  package's ``__init__``). So ``from autopilot_bridge import X`` inside autopilot_bridge's own
  submodules is an edge to ``autopilot_bridge/__init__.py``, which imports its submodules: a
  circle in practice (the submodule runs while the package is half-initialised).
- The parent packages a dotted import runs first are not edges: a package's submodule is always
  imported within its package, so that edge would make every package a circle.
- An import of a name the product does not have (``import numpy``) is no edge; one of a missing
  submodule of the product counts as an import of its nearest existing package.
"""

from __future__ import annotations

import ast
import pathlib
from collections import deque
from dataclasses import dataclass
import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
ROOTS = ("gcs", "autopilot_bridge", "sitl")

#: ring -> the top-level packages it must never import
FORBIDDEN = {
    "autopilot_bridge": ("gcs", "sitl"),
    "sitl": ("gcs", "autopilot_bridge"),
}


@dataclass(frozen=True)
class Where:
    path: str
    line: int

    def __str__(self) -> str:
        return f"{self.path}:{self.line}"


def discover(repo: pathlib.Path = REPO, roots: tuple[str, ...] = ROOTS) -> dict[str, pathlib.Path]:
    """Module name -> file for every ``.py`` under the product's packages.

    A folder without ``__init__.py`` (a namespace package) is a module too, mapped to the
    folder: importing it runs no code, so it has no edges.
    """
    modules: dict[str, pathlib.Path] = {}
    for root in roots:
        for path in sorted((repo / root).rglob("*.py")):
            parts = list(path.relative_to(repo).with_suffix("").parts)
            if "__pycache__" in parts:
                continue
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
            for i in range(1, len(parts)):
                modules.setdefault(".".join(parts[:i]), repo.joinpath(*parts[:i]))
    return modules


def _is_package(path: pathlib.Path) -> bool:
    return path.name == "__init__.py" or path.is_dir()


def _known(name: str, modules: dict[str, pathlib.Path]) -> str | None:
    """``name`` if the product has it, else its nearest existing product package, else None."""
    while name:
        if name in modules:
            return name
        name = name.rpartition(".")[0]
    return None


def imports_of(module: str, path: pathlib.Path, modules: dict[str, pathlib.Path],
               repo: pathlib.Path = REPO) -> list[tuple[str, str, Where]]:
    """``(raw target, resolved product module or "", where)`` for every import in ``path``.

    The raw target is the absolute dotted name imported (for the ring checks, product or not).
    """
    tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
    package = module if _is_package(path) else module.rpartition(".")[0]
    rel = str(path.relative_to(repo))
    out: list[tuple[str, str, Where]] = []
    for node in ast.walk(tree):
        where = Where(rel, getattr(node, "lineno", 0))
        if isinstance(node, ast.Import):
            for alias in node.names:
                out.append((alias.name, _known(alias.name, modules) or "", where))
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base_parts = package.split(".") if package else []
                up = node.level - 1
                if up > len(base_parts):
                    raise AssertionError(f"{where}: relative import beyond the top package")
                base = ".".join(base_parts[:len(base_parts) - up])
                target = ".".join(p for p in (base, node.module or "") if p)
            else:
                target = node.module or ""
            for alias in node.names:
                sub = f"{target}.{alias.name}" if alias.name != "*" else ""
                if sub and sub in modules:
                    out.append((sub, sub, where))
                else:
                    out.append((target, _known(target, modules) or "", where))
    return out


def build_graph(repo: pathlib.Path = REPO, roots: tuple[str, ...] = ROOTS):
    """``(modules, edges, raw)``: ``edges[a][b]`` and ``raw[a]`` list where each import is."""
    modules = discover(repo, roots)
    edges: dict[str, dict[str, list[Where]]] = {m: {} for m in modules}
    raw: dict[str, list[tuple[str, Where]]] = {m: [] for m in modules}
    for module, path in modules.items():
        if path.is_dir():
            continue
        for name, target, where in imports_of(module, path, modules, repo):
            raw[module].append((name, where))
            if target and target != module:
                edges[module].setdefault(target, []).append(where)
    return modules, edges, raw


def strongly_connected(edges: dict[str, dict[str, list[Where]]]) -> list[list[str]]:
    """Tarjan's components of more than one module (iterative: no recursion limit)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    on_stack: set[str] = set()
    stack: list[str] = []
    found: list[list[str]] = []
    counter = 0
    for start in sorted(edges):
        if start in index:
            continue
        work = [(start, iter(sorted(edges[start])))]
        index[start] = low[start] = counter
        counter += 1
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            advanced = False
            for child in children:
                if child not in index:
                    index[child] = low[child] = counter
                    counter += 1
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(edges[child]))))
                    advanced = True
                    break
                if child in on_stack:
                    low[node] = min(low[node], index[child])
            if advanced:
                continue
            work.pop()
            if work:
                parent = work[-1][0]
                low[parent] = min(low[parent], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.append(top)
                    if top == node:
                        break
                if len(comp) > 1:
                    found.append(sorted(comp))
    return sorted(found)


def shortest_cycle(comp: list[str], edges: dict[str, dict[str, list[Where]]]) -> list[str]:
    """One shortest loop through the component's first module (BFS inside the component)."""
    members = set(comp)
    start = comp[0]
    prev: dict[str, str] = {}
    queue = deque([start])
    while queue:
        node = queue.popleft()
        for child in sorted(edges[node]):
            if child not in members:
                continue
            if child == start:
                path = [node]
                while path[-1] != start:
                    path.append(prev[path[-1]])
                return list(reversed(path)) + [start]
            if child not in prev:
                prev[child] = node
                queue.append(child)
    raise AssertionError(f"no loop through {start} in {comp}")


def describe_cycles(edges: dict[str, dict[str, list[Where]]]) -> list[str]:
    lines = []
    for comp in strongly_connected(edges):
        loop = shortest_cycle(comp, edges)
        steps = ", ".join(f"{a} -> {b} ({edges[a][b][0]})" for a, b in zip(loop, loop[1:]))
        lines.append(f"circle of {len(comp)} modules {comp}; e.g. {steps}")
    return lines


def ring_breaches(raw: dict[str, list[tuple[str, Where]]], ring: str) -> list[str]:
    banned = FORBIDDEN[ring]
    return [
        f"{module} imports {name} ({where})"
        for module, found in sorted(raw.items())
        if module.split(".")[0] == ring
        for name, where in found
        if name.split(".")[0] in banned
    ]


_GRAPH = None


def _graph():
    global _GRAPH
    if _GRAPH is None:
        _GRAPH = build_graph()
    return _GRAPH


def _tree(tmp_path: pathlib.Path, files: dict[str, str]) -> pathlib.Path:
    for rel, text in files.items():
        f = tmp_path / rel
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text(text)
    return tmp_path


def test_the_reader_finds_every_kind_of_circle(tmp_path):
    """The checker itself: circles through type-only, function-level, relative and
    package-``__init__`` imports are all found, and a one-way tree has none."""
    repo = _tree(tmp_path, {
        # type-only: link <-> vehicle
        "pkg/__init__.py": "from pkg.vehicle import Vehicle\n",
        "pkg/link.py": ("from typing import TYPE_CHECKING\n"
                        "if TYPE_CHECKING:\n    from pkg.vehicle import Vehicle\n"),
        "pkg/vehicle.py": "from pkg.link import MavLink\n",
        # inside a function, relative: a <-> b
        "pkg/sub/__init__.py": "",
        "pkg/sub/a.py": "def f():\n    from . import b\n",
        "pkg/sub/b.py": "from .a import f\n",
        # a submodule importing its package, whose __init__ imports it
        "pkg/deep/__init__.py": "from pkg.deep.leaf import X\n",
        "pkg/deep/leaf.py": "from pkg.deep import other\nfrom pkg.deep import Y\nX = 1\n",
        "pkg/deep/other.py": "from ..sub import a\n",
        # one-way: no circle; an outside import is no edge
        "low/__init__.py": "",
        "low/top.py": "import numpy\nfrom low import base\nimport low.base as b\n",
        "low/base.py": "import os\n",
        # namespace package: no __init__ (no edges of its own)
        "low/ns/mod.py": "from low.ns import other\n",
        "low/ns/other.py": "import low.ns\n",
    })
    modules, edges, raw = build_graph(repo, ("pkg", "low"))
    assert edges["pkg.sub.a"] == {"pkg.sub.b": [Where("pkg/sub/a.py", 2)]}
    assert set(edges["pkg.deep.leaf"]) == {"pkg.deep.other", "pkg.deep"}
    assert set(edges["pkg.deep.other"]) == {"pkg.sub.a"}
    assert set(edges["low.top"]) == {"low.base"}
    assert modules["low.ns"].is_dir() and edges["low.ns"] == {}
    comps = strongly_connected(edges)
    assert comps == [["pkg.deep", "pkg.deep.leaf"], ["pkg.link", "pkg.vehicle"],
                     ["pkg.sub.a", "pkg.sub.b"]]
    text = "\n".join(describe_cycles(edges))
    assert "pkg.link -> pkg.vehicle (pkg/link.py:3)" in text
    assert "pkg.deep.leaf -> pkg.deep (pkg/deep/leaf.py:2)" in text


def test_the_rings_are_read_from_raw_imports(tmp_path):
    repo = _tree(tmp_path, {
        "autopilot_bridge/__init__.py": "",
        "autopilot_bridge/files.py": "def save():\n    from gcs.atomic import w\n",
        "sitl/__init__.py": "import autopilot_bridge.codec\n",
        "gcs/__init__.py": "from autopilot_bridge import files\nimport sitl\n",
    })
    _, _, raw = build_graph(repo)
    assert ring_breaches(raw, "autopilot_bridge") == [
        "autopilot_bridge.files imports gcs.atomic (autopilot_bridge/files.py:2)"]
    assert ring_breaches(raw, "sitl") == [
        "sitl imports autopilot_bridge.codec (sitl/__init__.py:1)"]


@pytest.mark.slow
def test_graph_sees_the_product():
    modules, edges, _ = _graph()
    for root in ROOTS:
        assert root in modules, f"{root}/__init__.py not found"
    # the reader resolves what the code imports: the bridge's package imports its link
    assert "autopilot_bridge.link" in edges["autopilot_bridge"]
    assert sum(len(v) for v in edges.values()) > len(modules)


def _cycles_within(prefixes: tuple[str, ...]) -> list[str]:
    _, edges, _ = _graph()
    kept = {
        m: {t: w for t, w in out.items() if t.split(".")[0] in prefixes}
        for m, out in edges.items()
        if m.split(".")[0] in prefixes
    }
    return describe_cycles(kept)


def test_no_import_circle_in_autopilot_bridge():
    cycles = _cycles_within(("autopilot_bridge",))
    assert not cycles, "import circles:\n" + "\n".join(cycles)


def test_no_import_circle_in_gcs():
    cycles = _cycles_within(("gcs",))
    assert not cycles, "import circles:\n" + "\n".join(cycles)


def test_no_import_circle_in_sitl():
    cycles = _cycles_within(("sitl",))
    assert not cycles, "import circles:\n" + "\n".join(cycles)


def test_no_import_circle_anywhere():
    _, edges, _ = _graph()
    cycles = describe_cycles(edges)
    assert not cycles, "import circles:\n" + "\n".join(cycles)


def test_autopilot_bridge_imports_neither_gcs_nor_sitl():
    breaches = ring_breaches(_graph()[2], "autopilot_bridge")
    assert not breaches, "\n".join(breaches)


def test_sitl_imports_neither_gcs_nor_autopilot_bridge():
    breaches = ring_breaches(_graph()[2], "sitl")
    assert not breaches, "\n".join(breaches)
