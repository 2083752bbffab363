"""CI cannot pass by skipping (issue 16, item 8): the suite's own tests that need PostgreSQL,
Chromium, Redis, Caddy and ruff, run in a child pytest with each of those hidden (a closed port, a
missing path, a PATH without ruff). On a developer's machine they skip, with the reason; under
``CI=true`` or ``LEADERID_REQUIRE_ALL=1`` every one of them fails and the run exits non-zero."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.app.live_server import free_port

ROOT = Path(__file__).resolve().parents[2]
NEEDING = [
    "tests/app/test_migrations.py::test_upgrade_head_matches_models[postgres]",  # PostgreSQL
    "tests/app/test_browser.py::test_participant_in_a_real_browser",             # Chromium
    "tests/app/test_rate_limit_workers.py::test_shared_limiter_counts_in_redis",  # Redis
    "tests/test_repository.py::test_ruff_clean",                                 # ruff
    "tests/app/test_deploy_stack.py::test_doctor_passes_on_the_stack",            # Caddy
]


def _run_hidden(tmp_path: Path, **flags: str) -> subprocess.CompletedProcess[str]:
    closed = free_port()
    env = {k: v for k, v in os.environ.items()
           if k not in ("CI", "LEADERID_REQUIRE_ALL") and not k.startswith("LEADERID_TEST_")}
    bin_dir = tmp_path / "bin"  # a PATH with python but without ruff
    bin_dir.mkdir(exist_ok=True)
    if not (bin_dir / "python").exists():
        (bin_dir / "python").symlink_to(sys.executable)
    env.update(LEADERID_TEST_PG=f"postgresql+psycopg://postgres@127.0.0.1:{closed}",
               LEADERID_TEST_REDIS=f"redis://127.0.0.1:{closed}",
               LEADERID_CHROMIUM=str(tmp_path / "no-such-chromium"), PATH=str(bin_dir),
               LEADERID_CADDY=str(tmp_path / "no-such-caddy"), **flags)
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-rfEs", "-p", "no:cacheprovider", "-o", "addopts=",
         *NEEDING], cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)


def _summary(output: str) -> str:
    return output.strip().splitlines()[-1]


@pytest.mark.slow
def test_missing_dependencies_skip_on_a_developers_machine(tmp_path: Path) -> None:
    result = _run_hidden(tmp_path)
    assert result.returncode == 0, result.stdout[-3000:]
    assert re.search(r"\b5 skipped\b", _summary(result.stdout)), result.stdout[-3000:]
    for what in ("PostgreSQL at", "Chromium is not installed", "Redis at", "ruff is not on PATH",
                 "Caddy is not installed"):
        assert what in result.stdout, what  # -rs shows why


@pytest.mark.slow
@pytest.mark.parametrize("flag", ["CI", "LEADERID_REQUIRE_ALL"])
def test_missing_dependencies_fail_under_ci(tmp_path: Path, flag: str) -> None:
    result = _run_hidden(tmp_path, **{flag: "true" if flag == "CI" else "1"})
    summary = _summary(result.stdout)
    assert result.returncode == 1, result.stdout[-3000:]
    assert "skipped" not in summary and "passed" not in summary, summary
    failed = len(re.findall(r"^(FAILED|ERROR) ", result.stdout, re.MULTILINE))
    assert failed == 5, result.stdout[-3000:]
    assert "a missing dependency fails the run instead of skipping" in result.stdout
