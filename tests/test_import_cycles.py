"""The modules of a package import each other without cycles, function-level imports
included (a cycle hidden in a function still ties two concepts into one)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def module_graph(pkg: Path) -> dict[str, set[str]]:
    mods = {p.stem for p in pkg.glob("*.py")}
    graph = {}
    for path in pkg.glob("*.py"):
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                names = [node.module.split(".")[0]] if node.module else \
                    [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module == pkg.name:
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and \
                    node.module.startswith(pkg.name + "."):
                names = [node.module.split(".")[1]]
            elif isinstance(node, ast.Import):
                names = [a.name.split(".")[1] for a in node.names
                         if a.name.startswith(pkg.name + ".")]
            else:
                continue
            deps |= {n for n in names if n in mods}
        graph[path.stem] = deps - {path.stem, "__init__"}
    return graph


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    for start in sorted(graph):
        stack = [(start, [start])]
        while stack:
            node, path = stack.pop()
            for nxt in sorted(graph.get(node, ())):
                if nxt == start:
                    return path + [nxt]
                if nxt not in path:
                    stack.append((nxt, path + [nxt]))
    return None


def test_the_cycle_finder_finds_a_cycle(tmp_path):
    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("def f():\n    from pkg.b import g\n")
    (pkg / "b.py").write_text("from . import a\n")
    assert cycle(module_graph(pkg)) == ["a", "b", "a"]


@pytest.mark.parametrize("package", ["dem", "common", "homogenisation", "micropolar_fem",
                                     "workflows"])
def test_no_import_cycle(package):
    assert cycle(module_graph(ROOT / package)) is None
