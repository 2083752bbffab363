"""Checkpoint files: weights + config + metrics + package version, with a ``kind`` that is checked.

Every stage writes ``torch.save`` dicts through ``save_checkpoint``; ``load_checkpoint`` refuses a
file of another kind, a corrupt file or weights of the wrong shape with a CheckpointError that says
which.
"""

from __future__ import annotations

import io
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import torch

__all__ = ["CheckpointError", "save_checkpoint", "load_checkpoint", "load_state_strict", "package_version"]


class CheckpointError(ValueError):
    """A checkpoint that cannot be used for what was asked."""


def package_version() -> str:
    try:
        return version("leaderid")
    except PackageNotFoundError:
        return "unknown"


def save_checkpoint(path: str | Path, *, kind: str, config: dict[str, Any], state_dict: dict[str, Any],
                    metrics: dict[str, Any] | None = None, extra: dict[str, Any] | None = None) -> Path:
    from training.provenance import provenance

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = {"provenance": provenance(), **(extra or {})}
    payload = {"format": "leaderid-checkpoint", "kind": kind, "config": config,
               "state_dict": {k: v.detach().cpu() if torch.is_tensor(v) else v for k, v in state_dict.items()},
               "metrics": metrics or {}, "version": package_version(), **extra}
    buf = io.BytesIO()
    torch.save(payload, buf)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(buf.getvalue())
    tmp.replace(path)
    return path


def load_checkpoint(path: str | Path, kind: str | tuple[str, ...] | None = None) -> dict[str, Any]:
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint file")
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises many types for a damaged file
        raise CheckpointError(f"{path}: not a readable checkpoint (truncated or corrupt?): {exc}") from exc
    if not isinstance(payload, dict) or payload.get("format") != "leaderid-checkpoint":
        raise CheckpointError(f"{path}: not a leaderid checkpoint")
    kinds = (kind,) if isinstance(kind, str) else kind
    if kinds is not None and payload.get("kind") not in kinds:
        raise CheckpointError(f"{path}: a {payload.get('kind')!r} checkpoint, expected {' or '.join(map(repr, kinds))}")
    return payload


def load_state_strict(module: torch.nn.Module, state_dict: dict[str, Any], path: str | Path) -> None:
    """load_state_dict with a message that names the mismatching tensors."""
    own = module.state_dict()
    missing = sorted(set(own) - set(state_dict))
    unexpected = sorted(set(state_dict) - set(own))
    wrong = [f"{k}: file {tuple(state_dict[k].shape)} vs model {tuple(own[k].shape)}"
             for k in own.keys() & state_dict.keys() if tuple(own[k].shape) != tuple(state_dict[k].shape)]
    if missing or unexpected or wrong:
        raise CheckpointError(f"{path}: weights do not fit this model; missing {missing[:5]}, unexpected {unexpected[:5]}, "
                              f"wrong shape {wrong[:5]}")
    module.load_state_dict(state_dict)
