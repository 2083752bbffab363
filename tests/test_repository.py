"""Repository-wide promises: ruff is clean, the layers import in one direction."""

import ast
import shutil
import subprocess
from pathlib import Path

import pytest

from tests.app.needs import missing

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    if shutil.which("ruff") is None:
        missing("ruff is not on PATH (it is installed with the test extra: pip install -e '.[test]')")
    result = subprocess.run(["ruff", "check", str(ROOT)], capture_output=True, text=True)
    assert result.returncode == 0, result.stdout + result.stderr


def _imports(package: str) -> set[str]:
    found = set()
    for path in (ROOT / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                found.update(a.name.split(".")[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                found.add(node.module.split(".")[0])
    return found


def test_layers_import_one_way():
    assert not _imports("sim") & {"training", "app"}, "sim must import nothing of leaderid"
    assert "app" not in _imports("training"), "training must never import app"


PACKAGES = ("sim", "training", "app", "benchmarks", "tests")


def _module_graph() -> dict[str, set[str]]:
    """Every module of the tree → the modules of the tree it imports (anywhere in the file)."""
    modules = {}
    for package in PACKAGES:
        for path in (ROOT / package).rglob("*.py"):
            name = ".".join(path.relative_to(ROOT).with_suffix("").parts)
            modules[name.removesuffix(".__init__")] = path

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets.update(known(a.name) for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                for a in node.names:
                    targets.add(known(f"{node.module}.{a.name}"))
        graph[name] = {t for t in targets if t and t != name}
    return graph


def test_no_import_cycles():
    """No two modules import each other, directly or through others (packages count as modules)."""
    graph = _module_graph()
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    cycles = []

    def visit(v: str) -> None:  # Tarjan's strongly connected components
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                component.append(w)
            if component:
                cycles.append(sorted([v, *component]))

    for v in graph:
        if v not in index:
            visit(v)
    assert not cycles, f"import cycles: {cycles}"
    uses = {(a.split(".")[0], b.split(".")[0]) for a, targets in graph.items() for b in targets}
    assert not {("benchmarks", "tests"), ("tests", "benchmarks")} <= uses, "benchmarks and tests import each other"


def test_no_source_file_over_400_lines():
    long = {str(p.relative_to(ROOT)): n for package in PACKAGES for p in (ROOT / package).rglob("*.py")
            if (n := len(p.read_text().splitlines())) > 400}
    assert not long, f"split these by job: {long}"


def test_no_tracked_document_over_200_kb():
    """A broken scripted edit once committed a 47 MB README (text inserted between every character)."""
    files = subprocess.run(["git", "ls-files", "*.md", "*.toml", "*.txt", "*.html", "*.css", "*.js"], cwd=ROOT,
                           capture_output=True, text=True, check=True).stdout.split()
    big = {f: (ROOT / f).stat().st_size for f in files if (ROOT / f).is_file() and (ROOT / f).stat().st_size > 200_000}
    assert not big, f"documents this large are a broken edit or belong elsewhere: {big}"


@pytest.mark.slow
def test_wheel_carries_the_site_files(tmp_path):
    """A non-editable install (`pip install .`, `pip install git+URL`) must find the templates,
    static files, migrations, the default study and the bundled artifacts inside the package."""
    import sys
    import zipfile

    build = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(ROOT)], capture_output=True, text=True)
    assert build.returncode == 0, build.stdout + build.stderr
    (wheel,) = tmp_path.glob("leaderid-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for name in ("templates/task.html", "static/task.js", "migrations/env.py",
                 "migrations/versions/0001_initial_study_schema.py"):
        assert f"app/_site/{name}" in names, name
        local = ROOT / name
        assert zipfile.ZipFile(wheel).read(f"app/_site/{name}") == local.read_bytes()
    assert "app/studies/default.toml" in names
    assert {"training/bundled/naive.pt", "training/bundled/ours.pt"} <= names
    assert not any("__pycache__" in n for n in names)
