"""The site's log file: DATA_DIR/logs/site.log (errors with their tracebacks, which participants
never see, and start-up lines)."""

from __future__ import annotations

import logging
from pathlib import Path

from app.settings import Settings

__all__ = ["setup_logging"]

LOGGERS = ("leaderid", "uvicorn.error")


def setup_logging(settings: Settings) -> Path:
    """Attach the file handler once per process; returns the log's path."""
    folder = settings.data_dir / "logs"
    folder.mkdir(parents=True, exist_ok=True)
    path = (folder / "site.log").resolve()
    for name in LOGGERS:
        logger = logging.getLogger(name)
        logger.setLevel(logging.INFO)
        if not any(getattr(h, "baseFilename", None) == str(path) for h in logger.handlers):
            handler = logging.FileHandler(path, encoding="utf-8")
            handler.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
            logger.addHandler(handler)
    return path
