"""The secret seed of a study's stimulus set.

``training.render.stimuli.build_stimulus_set`` derives everything from one seed (the episodes, the
stimulus ids, the media file names), and its code is public: whoever knows the seed can recompute
which agent leads in every video. So a study file should name no seed. Then the site draws one
(``secrets.randbits(63)``) the first time it builds the study's videos and keeps it in
``DATA_DIR/secrets.json`` (readable by its owner only) under the study's name: a rebuild from the
same data folder gives the same videos, and the seed never appears in anything served or
published with the code. (The stimulus set's own manifest.json records it too; it is never served.)
"""

from __future__ import annotations

import json
import os
import secrets
from pathlib import Path

__all__ = ["SECRETS_FILE", "study_seed"]

SECRETS_FILE = "secrets.json"
KEY = "stimulus_seeds"


def _read(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path} is not valid JSON ({exc}); restore it from a backup (it holds "
                         f"the secret seeds the stimulus sets were built with)") from exc
    if not isinstance(data, dict) or not isinstance(data.get(KEY, {}), dict):
        raise ValueError(f"{path}: expected {{\"{KEY}\": {{study name: seed}}}}")
    return data


def study_seed(data_dir: Path, name: str) -> int:
    """The study's secret seed, drawn and stored on first use."""
    path = Path(data_dir) / SECRETS_FILE
    data = _read(path)
    seeds = data.setdefault(KEY, {})
    if name in seeds:
        value = seeds[name]
        if not isinstance(value, int) or isinstance(value, bool) or value < 0:
            raise ValueError(f"{path}: the seed of study {name!r} must be an integer >= 0")
        return value
    seeds[name] = secrets.randbits(63)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w", encoding="utf-8") as handle:
        json.dump(data, handle, indent=1)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    return seeds[name]
