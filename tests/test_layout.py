"""The shape of the package ``icp_rl``: no import circles, no function over 80 lines.

Both checks read the source with ``ast`` (nothing is imported), so they hold for every code
path, including imports done inside functions.

- Function length: the lines of a function's body after its docstring, from the first
  statement to the last line of the ``def`` (nested functions count in their parent too).
  Numpydoc docstrings of public functions are long by design and do not count.
- Import circles: an edge ``A -> B`` for every ``import``/``from ... import`` statement of
  module ``A`` naming module ``B`` inside ``icp_rl``, at top level or inside a function (an
  import deferred into a function is still a circle, only a hidden one). ``from P import n``
  points at the submodule ``P.n`` when there is one, else at ``P``. Importing ``P.m`` also
  runs the ``__init__`` of every package above ``m`` that does not contain ``A``, so those
  packages get an edge too (a package importing its own submodules is not a circle). The
  graph spans all of ``icp_rl`` and the test fails on every circle in it.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "icp_rl"
MAX_BODY_LINES = 80


def body_lines(node: ast.FunctionDef | ast.AsyncFunctionDef) -> int:
    """Lines of ``node``'s body without its docstring."""
    body = node.body
    if (len(body) > 1 and isinstance(body[0], ast.Expr)
            and isinstance(body[0].value, ast.Constant) and isinstance(body[0].value.value, str)):
        body = body[1:]
    return node.end_lineno - body[0].lineno + 1


def long_functions(root: Path, limit: int = MAX_BODY_LINES) -> list[str]:
    out = []
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = body_lines(node)
                if n > limit:
                    out.append(f"{path.relative_to(root.parent)}:{node.lineno} {node.name}: "
                               f"{n} lines")
    return out


def module_names(package: Path) -> dict[str, Path]:
    """Dotted name -> file of every module under ``package`` (packages by ``__init__``)."""
    names = {}
    for path in package.rglob("*.py"):
        parts = list(path.relative_to(package.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        names[".".join(parts)] = path
    return names


def import_graph(package: Path) -> dict[str, set[str]]:
    modules = module_names(package)
    graph: dict[str, set[str]] = {name: set() for name in modules}
    for name, path in modules.items():
        is_package = path.name == "__init__.py"
        home = name if is_package else name.rpartition(".")[0]  # package of relative imports
        targets: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                targets.update(alias.name for alias in node.names)
            elif isinstance(node, ast.ImportFrom):
                if node.level:
                    base_parts = home.split(".")[:len(home.split(".")) - (node.level - 1)]
                    base = ".".join(base_parts + ([node.module] if node.module else []))
                else:
                    base = node.module or ""
                for alias in node.names:
                    sub = f"{base}.{alias.name}"
                    targets.add(sub if sub in modules else base)
        own = {".".join(name.split(".")[:k]) for k in range(1, name.count(".") + 2)}
        if not is_package:
            own.discard(name)
        for target in targets:
            while target and target not in modules:  # "import a.b.c" of a non-module name
                target = target.rpartition(".")[0]
            if not target or target == name:
                continue
            graph[name].add(target)
            parts = target.split(".")
            for k in range(1, len(parts)):
                parent = ".".join(parts[:k])
                if parent not in own and parent in modules:
                    graph[name].add(parent)
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components with more than one module (Tarjan)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_function_in_the_package_is_longer_than_80_lines():
    too_long = long_functions(PACKAGE)
    assert not too_long, "split these functions:\n" + "\n".join(too_long)


def test_the_package_has_no_import_circles():
    graph = import_graph(PACKAGE)
    assert {"icp_rl", "icp_rl.cli", "icp_rl.rl.transitions", "icp_rl.causal",
            "icp_rl.abstractions"} <= set(graph)  # the graph spans the whole package
    circles = cycles(graph)
    assert not circles, f"import circles: {circles}"


def test_the_rl_tables_import_downwards():
    """The column layout, then the table, then the moments every reader returns."""
    graph = import_graph(PACKAGE)
    rl = {name for name in graph if name.startswith("icp_rl.rl")}
    assert not graph["icp_rl.rl.layout"] & rl
    assert "icp_rl.rl.transitions" not in graph["icp_rl.rl.table_io"]
    assert "icp_rl.rl.table_io" in graph["icp_rl.rl.transitions"]
    assert "icp_rl.rl.transitions" in graph["icp_rl.rl.moments"]
    assert "icp_rl.rl.moments" in graph["icp_rl.rl.episodes"]
    assert "icp_rl.rl.logged" not in graph["icp_rl.rl.episodes"]
    assert {"icp_rl.rl.sources", "icp_rl.rl.moments"} <= graph["icp_rl.rl.logged"]
    assert "icp_rl.rl.episodes" in graph["icp_rl.rl.sources"]  # the kinds of icp_rl.io
    assert "icp_rl.rl.logged" not in graph["icp_rl.rl.sources"]


def test_the_causal_front_doors_import_downwards():
    graph = import_graph(PACKAGE)
    assert "icp_rl.causal.search.walk" in graph["icp_rl.causal.engines.linear"]
    assert "icp_rl.causal.search.walk" in graph["icp_rl.causal.engines.logistic"]
    assert "icp_rl.causal.engines.logistic" in graph["icp_rl.causal.front"]
    # the compiled kernels are on the ground floor: nothing of icp_rl.causal but each other
    assert graph["icp_rl.causal._kernels"] <= {"icp_rl.causal._kernels_numba"}
    assert "icp_rl.causal._kernels" in graph["icp_rl.causal.engines._gram"]
    assert "icp_rl.causal.scm.model" in graph["icp_rl.causal.scm.generators"]


def _write(root: Path, files: dict[str, str]) -> Path:
    for rel, text in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    return root / "pkg"


def test_a_circle_hidden_in_a_function_is_found(tmp_path):
    pkg = _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/a.py": "from .b import f\n",
        "pkg/b.py": "def f():\n    from . import a\n    return a\n",
        "pkg/c.py": "import pkg.a\n",
    })
    assert cycles(import_graph(pkg)) == [["pkg.a", "pkg.b"]]


def test_a_circle_through_a_package_init_is_found(tmp_path):
    pkg = _write(tmp_path, {
        "pkg/__init__.py": "",
        "pkg/sub/__init__.py": "from .front import g\n",
        "pkg/sub/front.py": "from ..shared import h\ndef g():\n    return h\n",
        "pkg/sub/core.py": "x = 1\n",
        "pkg/shared.py": "from .sub.core import x\ndef h():\n    return x\n",
    })
    # shared -> sub.core runs sub/__init__, which imports front, which imports shared.
    assert cycles(import_graph(pkg)) == [["pkg.shared", "pkg.sub", "pkg.sub.front"]]


def test_own_package_init_is_not_a_circle(tmp_path):
    pkg = _write(tmp_path, {
        "pkg/__init__.py": "from .a import f\nfrom .b import g\n",
        "pkg/a.py": "from .b import g\ndef f():\n    return g\n",
        "pkg/b.py": "def g():\n    return 1\n",
    })
    assert cycles(import_graph(pkg)) == []


def test_body_lines_leave_out_the_docstring(tmp_path):
    source = "def f():\n    '''Doc.\n\n    More.\n    '''\n" + "    x = 1\n" * 81
    (tmp_path / "m.py").write_text(source)
    assert long_functions(tmp_path) == [f"{tmp_path.name}/m.py:1 f: 81 lines"]
    (tmp_path / "m.py").write_text(source.replace("    x = 1\n", "", 1))
    assert long_functions(tmp_path) == []
