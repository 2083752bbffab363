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
