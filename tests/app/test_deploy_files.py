"""The files of ``deploy/`` as systemd and the site read them, and the how-to that shows them
(docs/how-to/deploy.md). The stack itself runs in test_deploy_stack.py."""

from __future__ import annotations

import shlex
import shutil
import subprocess
from pathlib import Path

import pytest

from app.settings import Settings
from tests.app.systemd_env import parse_environment_file, read_environment_file

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
TEMPLATE = DEPLOY / "leaderid.env.example"
HOW_TO = ROOT / "docs" / "how-to" / "deploy.md"


def unit_settings(path: Path = DEPLOY / "leaderid.service") -> dict[str, str]:
    """``Key=value`` of the unit's ``[Service]`` section (each key once in this unit)."""
    found, section = {}, None
    for line in path.read_text().splitlines():
        line = line.strip()
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
        elif section == "Service" and "=" in line and not line.startswith(("#", ";")):
            key, value = line.split("=", 1)
            assert key not in found, f"{key} twice"
            found[key] = value
    return found


def test_the_parser_follows_systemds_rules() -> None:
    text = "\n".join([
        "# a comment",
        "  ; another, after blanks",
        "PLAIN=a b  c   ",            # inner blanks kept, trailing ones dropped
        "HASH=redis://x/0  # not a comment",
        'DOUBLE="[\\"/srv/a.toml\\"]"',  # quotes removed, \" kept as "
        "SINGLE='[\"/srv/a.toml\"]'",  # verbatim
        'JSON=["/srv/a.toml"]',        # quotes after the first character are kept
        'KEEP="a\\nb \\$x \\\\"',        # \n stays as two characters; \$ and \\ unescape
        "JOINED=one\\",
        "two",
        "SPACED = value",
        "MIXED=\"a\"'b'c",
        "EMPTY=",
        "no equals sign here",
        "9BAD=ignored",
        "TWICE=first",
        "TWICE=second",
        "MULTI='x",
        "y'",
        "LAST=no newline at the end"])
    assert parse_environment_file(text) == {
        "PLAIN": "a b  c", "HASH": "redis://x/0  # not a comment",
        "DOUBLE": '["/srv/a.toml"]', "SINGLE": '["/srv/a.toml"]', "JSON": '["/srv/a.toml"]',
        "KEEP": "a\\nb $x \\", "JOINED": "onetwo", "SPACED": "value", "MIXED": "abc",
        "EMPTY": "", "TWICE": "second", "MULTI": "x\ny", "LAST": "no newline at the end"}


def test_the_template_gives_the_settings_it_says(monkeypatch: pytest.MonkeyPatch,
                                                 tmp_path: Path) -> None:
    values = read_environment_file(TEMPLATE)
    assert set(values) == {"LEADERID_ENV", "LEADERID_SECRET_KEY", "LEADERID_RESEARCHER_TOKEN",
                           "LEADERID_PUBLIC_URL", "LEADERID_DATA_DIR", "DATABASE_URL",
                           "LEADERID_REDIS_URL", "LEADERID_STUDY_FILES"}
    assert not any("#" in v or '"' in v or "'" in v for v in values.values()), values
    monkeypatch.chdir(tmp_path)
    for key, value in values.items():
        monkeypatch.setenv(key, value)
    settings = Settings()
    assert settings.env == "production"
    assert settings.study_files == [Path("/srv/leaderid/who-leads.toml")]
    assert settings.redis_url == "redis://127.0.0.1:6379/0"
    assert settings.data_dir == Path("/srv/leaderid/data")
    assert settings.database_url == "postgresql+psycopg://leaderid:DB_PASSWORD@127.0.0.1:5432/leaderid"
    assert settings.public_url == "https://study.example.org"
    # Left empty for the researcher to fill in: production refuses to start without them.
    with pytest.raises(ValueError, match="LEADERID_SECRET_KEY is not set"):
        settings.secret()


def test_a_shell_reads_the_template_the_same_way() -> None:
    """Not the documented way, but it must not go wrong either (the JSON-list trap)."""
    if shutil.which("bash") is None:
        pytest.skip("no bash")
    script = f"set -a; . {shlex.quote(str(TEMPLATE))}; env -0"
    shell = dict(item.split("=", 1) for item in subprocess.run(
        ["bash", "-c", script], capture_output=True, text=True, check=True,
        env={"PATH": "/usr/bin:/bin"}).stdout.split("\0") if "=" in item)
    systemd = read_environment_file(TEMPLATE)
    assert {k: shell[k] for k in systemd} == systemd


def test_comma_lists_and_json_lists_mean_the_same(monkeypatch: pytest.MonkeyPatch,
                                                  tmp_path: Path) -> None:
    monkeypatch.chdir(tmp_path)
    for value in ("/srv/a.toml, /srv/b.toml", '["/srv/a.toml", "/srv/b.toml"]'):
        monkeypatch.setenv("LEADERID_STUDY_FILES", value)
        monkeypatch.setenv("LEADERID_TURK_SUBMIT_HOSTS", "www.mturk.com,workersandbox.mturk.com")
        settings = Settings()
        assert settings.study_files == [Path("/srv/a.toml"), Path("/srv/b.toml")]
        assert settings.turk_submit_hosts == ["www.mturk.com", "workersandbox.mturk.com"]
    # What a shell makes of the JSON list once its quotes are gone: refused, with the way out.
    monkeypatch.setenv("LEADERID_STUDY_FILES", "[/srv/a.toml]")
    with pytest.raises(ValueError, match="write a comma-separated list instead"):
        Settings()


def test_unit_caddyfile_and_template_agree() -> None:
    unit = unit_settings()
    assert unit["EnvironmentFile"] == "/etc/leaderid.env"
    assert TEMPLATE.read_text().startswith("# /etc/leaderid.env:")
    command = shlex.split(unit["ExecStart"])
    assert command[:2] == ["/srv/leaderid/venv/bin/leaderid", "serve"]
    host, port = command[command.index("--host") + 1], command[command.index("--port") + 1]
    assert host == "127.0.0.1" and int(command[command.index("--workers") + 1]) > 1
    assert f"reverse_proxy {host}:{port}" in (DEPLOY / "Caddyfile").read_text()
    assert unit["User"] == "leaderid" and unit["WorkingDirectory"] == "/srv/leaderid"
    assert read_environment_file(TEMPLATE)["LEADERID_DATA_DIR"].startswith("/srv/leaderid/")


def test_the_how_to_shows_each_file_whole() -> None:
    page = HOW_TO.read_text()
    for name in ("Caddyfile", "leaderid.service", "leaderid.env.example"):
        assert (DEPLOY / name).read_text().rstrip() in page, f"deploy/{name} differs from the how-to"
    assert "site serve --prepare-only" in page and "site doctor --workers 2" in page
    assert "PROLIFIC_PID={{%PROLIFIC_PID%}}&STUDY_ID={{%STUDY_ID%}}&SESSION_ID={{%SESSION_ID%}}" in page
    assert "proxy_pass http://127.0.0.1:8000;" in page
