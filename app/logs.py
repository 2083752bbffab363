"""Process set-up of a serving process: the log file DATA_DIR/logs/site.log (errors with their
tracebacks, which participants never see, and start-up lines) and the garbage collector."""

from __future__ import annotations

import gc
import logging
from pathlib import Path

from app.settings import Settings

__all__ = ["freeze_startup_objects", "setup_logging"]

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
            handler.setFormatter(logging.Formatter(
                "%(asctime)s %(levelname)s %(name)s [pid %(process)d]: %(message)s"))
            logger.addHandler(handler)
    return path


def freeze_startup_objects() -> None:
    """Keep the collector off the objects every server has from start-up (frameworks, models).

    Measured under load: full collections walked about 290k objects and paused the whole server
    for 130-670 ms every 10-15 s, which queued every request in flight. Frozen objects are never
    walked again, so a full collection only looks at what requests left behind.
    """
    gc.collect()
    gc.freeze()
    gc.set_threshold(2_000, 10, 10)
