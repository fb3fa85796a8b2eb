"""The layering of the four packages, from their imports (module level and function level): runners may
import solvers, integrators and problems; integrators and solvers only problems; problems nothing of the
others. And no import circle among the modules of a package."""
from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("problems", "integrators", "solvers", "runners")
ALLOWED = {"problems": set(), "integrators": {"problems"}, "solvers": {"problems"},
           "runners": {"problems", "integrators", "solvers"}}


def _module_names() -> set[str]:
    return {".".join(f.relative_to(ROOT).with_suffix("").parts) for p in PACKAGES for f in (ROOT / p).rglob("*.py")}


MODULES = _module_names()


def _resolve(name: str) -> str | None:
    """The longest project module a dotted import name refers to (``a.b.c`` -> ``a.b`` if ``c`` is a name)."""
    parts = name.split(".")
    while parts:
        dotted = ".".join(parts)
        if dotted in MODULES:
            return dotted
        if dotted in PACKAGES or (ROOT / Path(*parts) / "__init__.py").exists():
            return dotted + ".__init__" if dotted + ".__init__" in MODULES else dotted
        parts = parts[:-1]
    return None


def _imports(path: Path) -> set[str]:
    """Project modules imported anywhere in ``path`` (dotted names)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for n in names:
            if n.split(".")[0] in PACKAGES:
                m = _resolve(n)
                if m is not None:
                    out.add(m)
    return out


def _graph() -> dict[str, set[str]]:
    return {".".join(f.relative_to(ROOT).with_suffix("").parts): _imports(f)
            for p in PACKAGES for f in sorted((ROOT / p).rglob("*.py"))}


def test_packages_import_only_downwards():
    bad = [(m, i) for m, deps in _graph().items() for i in deps
           if i.split(".")[0] != m.split(".")[0] and i.split(".")[0] not in ALLOWED[m.split(".")[0]]]
    assert not bad, f"imports against the layering: {bad}"


def test_no_import_circle():
    graph = _graph()
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if d not in graph:
                continue
            if state.get(d) == 1:
                raise AssertionError(f"import circle: {' -> '.join(stack[stack.index(d):] + [d])}")
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)


def test_the_checks_see_real_edges_and_catch_a_circle(monkeypatch):
    graph = _graph()
    assert "problems.ocp" in graph["solvers.iddp"] and "runners.reporting.report" in graph["runners.reporting.reference"]
    monkeypatch.setitem(globals(), "_graph", lambda: {"a.x": {"a.y"}, "a.y": {"a.x"}})
    try:
        test_no_import_circle()
    except AssertionError as e:
        assert "a.x -> a.y -> a.x" in str(e)
    else:
        raise AssertionError("a circle was not detected")
