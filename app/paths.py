"""Where the site's files live: templates, static files, migrations and the bundled study.

They sit beside the ``app`` package in the project checkout (the package is installed editable),
so every path is found from this file, never from the working directory.
"""

from __future__ import annotations

from pathlib import Path

PACKAGE_DIR = Path(__file__).resolve().parent
PROJECT_DIR = PACKAGE_DIR.parent
TEMPLATES_DIR = PROJECT_DIR / "templates"
STATIC_DIR = PROJECT_DIR / "static"
MIGRATIONS_DIR = PROJECT_DIR / "migrations"
DEFAULT_STUDY_FILE = PACKAGE_DIR / "studies" / "default.toml"


def require_dir(path: Path, what: str) -> Path:
    """The folder, or a clear error when the checkout is incomplete."""
    if not path.is_dir():
        raise FileNotFoundError(
            f"{what} folder {path} is missing; leaderid expects its checkout layout "
            f"(install it editable with `pip install -e .` from the repository)")
    return path
