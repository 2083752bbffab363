"""The documentation site builds with ``mkdocs build --strict``: a broken link, a page missing from
the nav, a bad mkdocstrings target or any other warning fails (under CI a missing mkdocs fails too)."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys

import pytest

from tests.app.needs import missing
from tests.docs.pages import ROOT


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_site_builds_strictly(tmp_path):
    for module in ("mkdocs", "material", "mkdocstrings", "mkdocstrings_handlers.python"):
        if importlib.util.find_spec(module.split(".")[0]) is None:
            missing(f"{module} is not installed: pip install -e \".[docs]\"")
    run = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                          str(ROOT / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
                         capture_output=True, text=True, env={**os.environ, "NO_MKDOCS_2_WARNING": "1"})
    assert run.returncode == 0, run.stdout + run.stderr
    assert (tmp_path / "site" / "reference" / "study-file" / "index.html").is_file()
    assert (tmp_path / "site" / "tutorial" / "first-study" / "index.html").is_file()
