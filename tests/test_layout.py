"""The house's layering, from the import statements of every module (read with
ast, nothing imported): twin/ names nothing of the server or the web stack,
FastAPI lives in the API room and the app factory only, uvicorn in the serve
command only, and no project module imports itself round a cycle."""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("twin", "server", "workcell")
WEB = ("fastapi", "starlette", "uvicorn", "viser")


def _module(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """Every module a file imports (module-level or inside a function), absolute."""
    mod = _module(path)
    pkg = mod if path.name == "__init__.py" else mod.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - (node.level - 1)]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            out.add(name)
            out.update(f"{name}.{a.name}" for a in node.names)  # `from pkg import module`
    return out


def _graph() -> dict[str, set[str]]:
    files = {_module(p): p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")}
    return {m: {i for i in _imports(p) if i in files} | {i for i in _imports(p) if i.split(".")[0] in WEB}
            for m, p in files.items()}


def test_the_twin_imports_nothing_of_the_server_or_the_web():
    for mod, deps in _graph().items():
        if mod.split(".")[0] == "twin":
            bad = {d for d in deps if d.split(".")[0] in ("server", "workcell", *WEB)}
            assert not bad, (mod, bad)


def test_fastapi_only_in_the_api_room_and_the_app_factory():
    for mod, deps in _graph().items():
        web = {d.split(".")[0] for d in deps} & {"fastapi", "starlette"}
        if web:
            assert mod.startswith("server.api") or mod == "server.app", (mod, web)
        if "uvicorn" in {d.split(".")[0] for d in deps}:  # the command, and the protocol it serves with
            assert mod in ("server.main", "server.transport"), mod


def test_no_import_cycle():
    graph = {m: {d for d in deps if d.split(".")[0] in PACKAGES and d != m} for m, deps in _graph().items()}
    # a package's __init__ that imports its own modules is not a cycle through them
    graph = {m: {d for d in deps if not m.startswith(d + ".")} for m, deps in graph.items()}
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> None:
        state[m] = 1
        stack.append(m)
        for d in sorted(graph.get(m, ())):
            if state.get(d) == 1:
                raise AssertionError("import cycle: " + " -> ".join(stack[stack.index(d):] + [d]))
            if d not in state:
                visit(d)
        stack.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
