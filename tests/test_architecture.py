"""The package's shape, read from the source with ``ast``: steps are thin and independent.

- every module in ``skyplan/steps/`` is a step of the step table, and no step imports another
  step (shared algorithms live in geometry/, recon/, missions/ or a top-level module);
- only the orchestrators (the CLI, ``skyplan.demo``, ``skyplan.site_run``) import steps;
- no import cycle between skyplan's modules (imports inside functions included);
- no function in ``skyplan/steps/`` is longer than :data:`MAX_STEP_FUNCTION_LINES`.
"""

from __future__ import annotations

import ast
from pathlib import Path

from skyplan.pipeline import TABLE

PKG = Path(__file__).resolve().parents[1] / "skyplan"
ORCHESTRATORS = ("skyplan.cli", "skyplan.demo", "skyplan.site_run")
MAX_STEP_FUNCTION_LINES = 80


def _modules() -> dict[str, Path]:
    out = {}
    for p in sorted(PKG.rglob("*.py")):
        parts = list(p.relative_to(PKG.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        out[".".join(parts)] = p
    return out


MODULES = _modules()


def _resolve(name: str) -> str | None:
    """The skyplan module ``name`` (a module, or a name inside one) lives in."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def imports(module: str) -> set[str]:
    """skyplan modules that ``module`` imports anywhere in its source (functions included)."""
    tree = ast.parse(MODULES[module].read_text())
    pkg = module if MODULES[module].name == "__init__.py" else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg.split(".")[:len(pkg.split(".")) - node.level + 1]
                base = ".".join([*up, *([base] if base else [])])
            names = [base, *(f"{base}.{a.name}" for a in node.names)]
        else:
            continue
        for n in names:
            r = _resolve(n) if n.startswith("skyplan") else None
            if r and r != module:
                found.add(r)
    return found


def _is_step(module: str) -> bool:
    return module.startswith("skyplan.steps.")


def test_every_step_module_is_a_step_of_the_table():
    steps = {m for m in MODULES if _is_step(m)}
    assert steps == {s.module for s in TABLE.values()}


def test_no_step_imports_another_step():
    bad = [f"{m} imports {o}" for m in MODULES if _is_step(m)
           for o in sorted(imports(m)) if _is_step(o) or o == "skyplan.steps"]
    assert not bad, bad


def test_only_orchestrators_import_steps():
    bad = [f"{m} imports {o}" for m in MODULES
           if not _is_step(m) and not m.startswith(ORCHESTRATORS)
           for o in sorted(imports(m)) if _is_step(o)]
    assert not bad, bad


def test_no_import_cycle():
    graph = {m: imports(m) for m in MODULES}
    state: dict[str, int] = {}   # 1 on the current path, 2 done
    cycles: list[list[str]] = []

    def visit(m: str, path: list[str]) -> None:
        state[m] = 1
        for o in sorted(graph[m]):
            if state.get(o) == 1:
                cycles.append([*path[path.index(o):], o])
            elif o not in state:
                visit(o, [*path, o])
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m, [m])
    assert not cycles, [" -> ".join(c) for c in cycles]


def test_import_reader_resolves_imports(tmp_path):
    """The import reader resolves absolute and relative imports inside functions."""
    pkg = tmp_path / "skyplan"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "sub" / "__init__.py").write_text("")
    (pkg / "sub" / "a.py").write_text("def f():\n    from .b import g\n")
    (pkg / "sub" / "b.py").write_text("from skyplan.sub import a\n")
    global MODULES
    saved = MODULES
    try:
        MODULES = {"skyplan": pkg / "__init__.py", "skyplan.sub": pkg / "sub" / "__init__.py",
                   "skyplan.sub.a": pkg / "sub" / "a.py", "skyplan.sub.b": pkg / "sub" / "b.py"}
        assert imports("skyplan.sub.a") == {"skyplan.sub.b"}
        assert imports("skyplan.sub.b") == {"skyplan.sub", "skyplan.sub.a"}
    finally:
        MODULES = saved


def test_step_functions_are_short():
    long = []
    for m, p in MODULES.items():
        if not _is_step(m):
            continue
        for node in ast.walk(ast.parse(p.read_text())):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_STEP_FUNCTION_LINES:
                    long.append(f"{m}.{node.name}: {n} lines")
    assert not long, long
