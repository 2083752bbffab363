"""What made an artifact: the command, the commit, the package versions. Written by code into every
checkpoint, genome, stage marker and bundled metrics file, never by hand."""

from __future__ import annotations

import platform
import shlex
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

__all__ = ["provenance", "git_commit", "pin_commit", "cpu"]

_ROOT = Path(__file__).resolve().parent.parent
_PACKAGES = ("leaderid", "torch", "numpy", "scipy")


def git_commit() -> str:
    """The checkout's commit, with ``+dirty`` when tracked files of ``sim/`` or ``training/`` (all that
    training code imports) differ from it; "unknown" outside git."""
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=_ROOT, capture_output=True, text=True,
                              timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", "sim", "training"], cwd=_ROOT,
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return head + ("+dirty" if dirty else "")


_PINNED: str | None = None


def pin_commit() -> str:
    """Take this process's commit now, at its start, for every provenance it writes later: a long run
    whose checkout moves on meanwhile (a commit during a training chain) ran the code it started with,
    not the commit its last stage finished under. A second call keeps the first commit."""
    global _PINNED
    if _PINNED is None:
        _PINNED = git_commit()
    return _PINNED


def _version(name: str) -> str:
    try:
        return version(name)
    except PackageNotFoundError:
        return "not installed"


def cpu() -> dict[str, str]:
    """The CPU's model name and the vector unit torch dispatches to (``AVX2``, ``AVX512``, ...): fp32
    results agree bit for bit only between CPUs on which both agree (the math libraries pick other
    kernels, and so other summation orders, on other CPUs)."""
    import torch

    model = platform.processor() or "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"model": model, "torch_capability": str(torch.backends.cpu.get_cpu_capability())}


def provenance(command: list[str] | None = None) -> dict[str, Any]:
    """``command`` defaults to this process's command line, as ``leaderid ...`` when run through it."""
    argv = list(sys.argv if command is None else command)
    if argv and (Path(argv[0]).name in ("leaderid", "__main__.py") or Path(argv[0]).parts[-2:] == ("app", "cli.py")):
        argv[0] = "leaderid"  # the entry point, `python -m app.cli` and `python app/cli.py` are one command
    return {"command": shlex.join(argv), "commit": _PINNED or git_commit(), "python": platform.python_version(),
            "packages": {p: _version(p) for p in _PACKAGES}, "machine": platform.machine(), "cpu": cpu()}
