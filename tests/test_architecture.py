"""The layers hold: no import cycle among the workbench's modules, and only the generator, the
evaluation and the app import the synthetic generator (:mod:`workbench.synth`).

The import graph is read from the source, not from ``sys.modules``: every ``import`` and
``from ... import`` anywhere in a module (inside functions and methods too, where a cycle hides
from the interpreter), relative imports resolved against the module's package, and
``importlib.import_module("...")`` / ``__import__("...")`` with a constant string. An edge goes
to the deepest workbench module a statement names (``from workbench.session import model`` is an
edge to ``workbench.session.model``); the package ``__init__`` that Python runs first is not
counted as an edge, since a package re-exporting its submodules is not a cycle.
"""

from __future__ import annotations

import ast
import itertools
from collections import defaultdict, deque
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

# Who may import workbench.synth: the generator itself, the evaluation against its truth, and
# the app (the command line and the demo script).
SYNTH_ALLOWED_PACKAGES = ("workbench.synth", "workbench.evaluate")
SYNTH_ALLOWED_MODULES = ("workbench.cli", "workbench.demo")
SYNTH_ALLOWED_PREFIXES = ("workbench.cli_",)  # workbench/cli_*.py, the command line's helpers


@dataclass(frozen=True)
class Edge:
    """One import: module ``source`` names module ``target`` at ``line`` of ``path``."""

    source: str
    target: str
    path: Path
    line: int


def find_modules(root: Path, package: str = "workbench") -> dict[str, Path]:
    """Every module of ``package`` under ``root``: dotted name -> file (``__init__`` files
    named by their package)."""
    mods = {}
    for p in sorted((root / package).rglob("*.py")):
        parts = p.relative_to(root).with_suffix("").parts
        if parts[-1] == "__init__":
            parts = parts[:-1]
        mods[".".join(parts)] = p
    return mods


def _package_of(module: str, path: Path) -> str:
    """The package a relative import in ``module`` is resolved against."""
    return module if path.name == "__init__.py" else module.rpartition(".")[0]


def _absolute(module: str, path: Path, name: str, level: int) -> str:
    """The absolute dotted name of ``from <level dots><name>`` in ``module``."""
    if not level:
        return name
    parts = _package_of(module, path).split(".")
    if level - 1 > len(parts) - 1:
        raise ValueError(f"{path}: a relative import goes above the top package")
    parts = parts[: len(parts) - (level - 1)]
    return ".".join(parts + ([name] if name else []))


def _constant_str(node) -> str | None:
    return node.value if isinstance(node, ast.Constant) and isinstance(node.value, str) else None


def _called_name(func) -> str:
    """``import_module`` for ``importlib.import_module`` or a bare ``import_module``."""
    if isinstance(func, ast.Name):
        return func.id
    if isinstance(func, ast.Attribute):
        return func.attr
    return ""


def _from(base: str, names: list[str], mods) -> list[str]:
    """``from base import names``: the submodules among the names, and base itself unless every
    name is a submodule (then base is only the package Python runs first)."""
    subs = [f"{base}.{n}" for n in names if f"{base}.{n}" in mods]
    return subs if names and len(subs) == len(names) else [*subs, base]


def _named(module: str, path: Path, node, mods) -> list[str]:
    """The dotted names an import statement or a constant dynamic import asks for."""
    if isinstance(node, ast.Import):
        return [a.name for a in node.names]
    if isinstance(node, ast.ImportFrom):
        base = _absolute(module, path, node.module or "", node.level)
        return _from(base, [a.name for a in node.names], mods)
    if isinstance(node, ast.Call) and node.args:
        name = _constant_str(node.args[0])
        called = _called_name(node.func)
        if name is None or called not in ("import_module", "__import__"):
            return []
        if called == "import_module" and name.startswith("."):
            package = next((_constant_str(k.value) for k in node.keywords if k.arg == "package"), None)
            if package is None and len(node.args) > 1:
                package = _constant_str(node.args[1])
            if package is None:
                return []
            level = len(name) - len(name.lstrip("."))
            parts = package.split(".")
            name = ".".join(parts[: len(parts) - (level - 1)] + ([name.lstrip(".")] if name.lstrip(".") else []))
        if called == "__import__":
            fromlist = next((k.value for k in node.keywords if k.arg == "fromlist"), None)
            if fromlist is None and len(node.args) > 3:
                fromlist = node.args[3]
            if isinstance(fromlist, (ast.List, ast.Tuple)) and fromlist.elts:
                return _from(name, [s for s in map(_constant_str, fromlist.elts) if s], mods)
        return [name]
    return []


def import_edges(root: Path, package: str = "workbench") -> tuple[dict[str, Path], list[Edge]]:
    """The modules of ``package`` and every import edge between two of them (self-imports dropped)."""
    mods = find_modules(root, package)
    edges = []
    for module, path in mods.items():
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if not isinstance(node, (ast.Import, ast.ImportFrom, ast.Call)):
                continue
            targets = set()
            for name in _named(module, path, node, mods):
                while name and name not in mods:  # workbench.x.y.func -> workbench.x.y
                    name = name.rpartition(".")[0]
                if name and name != module:
                    targets.add(name)
            edges += [Edge(module, t, path, node.lineno) for t in sorted(targets)]
    return mods, edges


def strongly_connected(nodes, graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan), each sorted."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return sorted(out)


def shortest_cycle(component: list[str], graph: dict[str, set[str]]) -> list[str]:
    """A shortest cycle through the component's first module, staying inside the component:
    [a, b, ..., a]."""
    start, inside = component[0], set(component)
    prev, queue = {start: None}, deque([start])
    while queue:
        v = queue.popleft()
        for w in sorted(graph.get(v, ())):
            if w == start:
                path = [v]
                while prev[path[-1]] is not None:
                    path.append(prev[path[-1]])
                return [start, *reversed(path[:-1]), start] if len(path) > 1 else [start, v, start]
            if w in inside and w not in prev:
                prev[w] = v
                queue.append(w)
    raise AssertionError(f"no cycle through {start} in its component")


def cycle_report(mods: dict[str, Path], edges: list[Edge]) -> list[str]:
    """One line per import cycle: its modules, and one shortest cycle with the lines that make it."""
    graph, where = defaultdict(set), defaultdict(list)
    for e in edges:
        graph[e.source].add(e.target)
        where[e.source, e.target].append(e.line)
    lines = []
    for comp in strongly_connected(mods, graph):
        cyc = shortest_cycle(comp, graph)
        steps = " -> ".join(
            f"{a} (line {','.join(map(str, sorted(set(where[a, b]))))})" for a, b in itertools.pairwise(cyc)
        )
        lines.append(f"cycle of {len(comp)} modules {comp}: {steps} -> {cyc[-1]}")
    return lines


def may_import_synth(module: str) -> bool:
    return (module in SYNTH_ALLOWED_MODULES or module.startswith(SYNTH_ALLOWED_PREFIXES)
            or any(module == p or module.startswith(p + ".") for p in SYNTH_ALLOWED_PACKAGES))


# ---------------------------------------------------------------------------------------
# The reader itself, on a made-up package whose edges are known


def _write(root: Path, files: dict[str, str]):
    for rel, text in files.items():
        p = root / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)


def test_the_reader_sees_every_kind_of_import(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "from .a import f\n",
        "pkg/a.py": "import os\n\ndef f():\n    from . import b\n    return b\n",
        "pkg/b.py": "def g():\n    from .sub.c import h\n    return h\n",
        "pkg/sub/__init__.py": "",
        "pkg/sub/c.py": ("import importlib\n\ndef h():\n    importlib.import_module('pkg.d')\n"
                         "    return __import__('pkg.sub', fromlist=['e'])\n"),
        "pkg/d.py": "from .sub import e\n",
        "pkg/sub/e.py": "class K:\n    def m(self):\n        from ..a import f\n        return f\n",
        "pkg/lone.py": "import pkg.sub.c as c\nfrom pkg import lone\n",
    })
    mods, edges = import_edges(tmp_path, "pkg")
    assert set(mods) == {"pkg", "pkg.a", "pkg.b", "pkg.sub", "pkg.sub.c", "pkg.d", "pkg.sub.e", "pkg.lone"}
    got = {(e.source, e.target, e.line) for e in edges}
    assert got == {
        ("pkg", "pkg.a", 1),
        ("pkg.a", "pkg.b", 4),          # relative, inside a function
        ("pkg.b", "pkg.sub.c", 2),      # two-part relative module, inside a function
        ("pkg.sub.c", "pkg.d", 4),      # importlib.import_module with a constant
        ("pkg.sub.c", "pkg.sub.e", 5),  # __import__ with a fromlist naming a submodule
        ("pkg.d", "pkg.sub.e", 1),
        ("pkg.sub.e", "pkg.a", 3),      # two dots, inside a method
        ("pkg.lone", "pkg.sub.c", 1),   # `from pkg import lone` in lone itself is no edge
    }


def test_a_cycle_is_found_and_named_with_its_lines(tmp_path):
    _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from pkg import b\n",
        "pkg/b.py": "def f():\n    from . import c\n",
        "pkg/c.py": "\n\ndef g():\n    import pkg.a\n",
        "pkg/d.py": "import importlib\nimportlib.import_module('.e', package='pkg')\n",
        "pkg/e.py": "__import__('pkg.d')\n",
        "pkg/f.py": "import pkg.a\n",  # into a cycle, not part of one
    })
    mods, edges = import_edges(tmp_path, "pkg")
    report = cycle_report(mods, edges)
    assert report == [
        "cycle of 3 modules ['pkg.a', 'pkg.b', 'pkg.c']: pkg.a (line 1) -> pkg.b (line 2) -> pkg.c (line 4) -> pkg.a",
        "cycle of 2 modules ['pkg.d', 'pkg.e']: pkg.d (line 2) -> pkg.e (line 1) -> pkg.d",
    ]


def test_who_may_import_synth():
    assert may_import_synth("workbench.synth.generate") and may_import_synth("workbench.evaluate.judge")
    assert may_import_synth("workbench.cli") and may_import_synth("workbench.demo")
    assert may_import_synth("workbench.cli_args")
    assert not may_import_synth("workbench.synthetic") and not may_import_synth("workbench.render.figures")
    assert not may_import_synth("workbench.dashboard.demo") and not may_import_synth("workbench.pipeline")


# ---------------------------------------------------------------------------------------
# The workbench


@pytest.fixture(scope="module")
def workbench_graph():
    mods, edges = import_edges(ROOT)
    # the reader found the package: its top modules and imports made inside functions
    assert {"workbench", "workbench.cli", "workbench.pipeline", "workbench.capture.camera"} <= set(mods)
    assert len(edges) > 200
    return mods, edges


def test_no_import_cycle(workbench_graph):
    report = cycle_report(*workbench_graph)
    assert not report, ("import cycles (counting imports inside functions; each line number is the import made by "
                        "the module before the arrow):\n" + "\n".join(report))


def test_only_the_generator_the_evaluation_and_the_app_import_synth(workbench_graph):
    _, edges = workbench_graph
    bad = sorted(f"{e.path.relative_to(ROOT)}:{e.line}: {e.source} imports {e.target}"
                 for e in edges if e.target.split(".")[:2] == ["workbench", "synth"] and not may_import_synth(e.source))
    assert not bad, ("only workbench/synth/, workbench/evaluate/, workbench/cli.py and workbench/demo.py may import "
                     "workbench.synth:\n" + "\n".join(bad))


def _calls(node) -> set[str]:
    """Names of what a function calls (``f()`` -> f, ``x.f()`` -> f)."""
    out = set()
    for n in ast.walk(node):
        if isinstance(n, ast.Call):
            f = n.func
            out.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
    return out


def test_every_place_that_makes_a_plotter_marks_the_process():
    """A process that has rendered must not fork a child that renders (Mesa's GL state does
    not survive a fork; :func:`workbench.render.offscreen.gl_used` is how the executor and the
    demo's GIF know). So every function that makes a PyVista ``Plotter`` calls
    ``mark_gl_used``: the one that did not (the dashboard's renderer) hung a forked child."""
    bad = []
    for path in sorted((ROOT / "workbench").rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for fn in ast.walk(tree):
            if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                calls = _calls(fn)
                if "Plotter" in calls and "mark_gl_used" not in calls:
                    bad.append(f"{path.relative_to(ROOT)}:{fn.lineno} {fn.name}")
    found = sum("Plotter(" in p.read_text(encoding="utf-8") for p in (ROOT / "workbench").rglob("*.py"))
    assert found >= 3, found                    # the scan sees the plotters (offscreen, camera view, dashboard)
    assert not bad, "functions that make a Plotter without mark_gl_used():\n" + "\n".join(bad)
