"""The documented production stack on one machine, for tests/app/test_deploy_stack.py: Caddy run
from the committed ``deploy/Caddyfile``, the unit's ``ExecStart`` command with the environment
that ``deploy/leaderid.env.example`` gives under systemd's rules, and a Chromium that trusts
Caddy's own certificate authority (and nothing more than a normal browser does).

What differs from a server, and why, is all here:

- the Caddyfile's site name and upstream port are replaced (``study.example.org`` by
  ``localhost:PORT``, ``127.0.0.1:8000`` by the app's free port); a global options block is put
  in front (no admin endpoint, certificates from Caddy's internal authority instead of Let's
  Encrypt, listen on 127.0.0.1 only, no port 80, and never touch the system's trust store);
  a second site stands in for MTurk (``workersandbox.mturk.com`` on another free port, mapped
  there for Chromium with ``--host-resolver-rules``), serving the HIT page that frames the study
  and answering its ``/mturk/externalSubmit``;
- the environment template's example values are replaced by this machine's (paths under a
  temporary folder, the scratch database, the test Redis, fresh secrets), and one line is added:
  a fresh ``LEADERID_REDIS_PREFIX``, so the per-address counts of one run never meet another's;
- ``/srv/leaderid/venv/bin/leaderid`` in ``ExecStart`` is this Python's ``-m app.cli``.
"""

from __future__ import annotations

import html
import os
import secrets
import shlex
import ssl
import subprocess
import sys
import time
from pathlib import Path

import httpx

from tests.app.live_server import free_port
from tests.app.systemd_env import read_environment_file

__all__ = ["CaddyStack", "MTURK_HOST", "executable", "nss_home", "python_command", "service_command",
           "service_environment"]

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
MTURK_HOST = "workersandbox.mturk.com"


def _replace_once(text: str, old: str, new: str, what: str) -> str:
    assert text.count(old) == 1, f"{what}: expected {old!r} exactly once"
    return text.replace(old, new)


def service_environment(folder: Path, database_url: str, redis: str, public_url: str) -> dict[str, str]:
    """The template with this machine's values, written to ``folder/leaderid.env`` and read back
    the way systemd reads an ``EnvironmentFile=``."""
    text = (DEPLOY / "leaderid.env.example").read_text()
    for name in ("LEADERID_SECRET_KEY", "LEADERID_RESEARCHER_TOKEN"):
        text = _replace_once(text, f"\n{name}=\n", f"\n{name}={secrets.token_urlsafe(32)}\n", name)
    text = _replace_once(text, "=https://study.example.org\n", f"={public_url}\n", "public URL")
    text = _replace_once(text, "=postgresql://leaderid:DB_PASSWORD@127.0.0.1:5432/leaderid\n",
                         f"={database_url}\n", "database")
    text = _replace_once(text, "=redis://127.0.0.1:6379/0\n", f"={redis}\n", "Redis")
    assert text.count("/srv/leaderid/") == 2, "the data folder and the study file"
    text = text.replace("/srv/leaderid/", f"{folder}/")
    text += f"LEADERID_REDIS_PREFIX=t{secrets.token_hex(6)}\n"
    path = folder / "leaderid.env"
    path.write_text(text)
    return read_environment_file(path)


def service_command(port: int) -> list[str]:
    """The unit's ``ExecStart`` arguments after ``serve``, with ``port`` for 8000."""
    lines = [line for line in (DEPLOY / "leaderid.service").read_text().splitlines()
             if line.startswith("ExecStart=")]
    assert len(lines) == 1
    command = shlex.split(lines[0].removeprefix("ExecStart="))
    assert command[:2] == ["/srv/leaderid/venv/bin/leaderid", "serve"]
    args = command[2:]
    args[args.index("--port") + 1] = str(port)
    return args


class CaddyStack:
    """``caddy run`` with the derived configuration; ``root_certificate`` once it has started."""

    def __init__(self, caddy: str, folder: Path, app_port: int) -> None:
        self.caddy, self.folder = caddy, folder
        self.port, self.mturk_port, self.http_port = free_port(), free_port(), free_port()
        self.data = folder / "xdg-data"
        (folder / "hit").mkdir(parents=True, exist_ok=True)
        site = (DEPLOY / "Caddyfile").read_text()
        site = _replace_once(site, "study.example.org {", f"localhost:{self.port} {{", "site name")
        site = _replace_once(site, "reverse_proxy 127.0.0.1:8000",
                             f"reverse_proxy 127.0.0.1:{app_port}", "upstream")
        self.config = folder / "Caddyfile"
        self.config.write_text(f"""{{
\tadmin off
\tlocal_certs
\tskip_install_trust
\tdefault_bind 127.0.0.1
\thttp_port {self.http_port}
}}

{site}
{MTURK_HOST}:{self.mturk_port} {{
\thandle /mturk/externalSubmit {{
\t\trespond "HIT submitted" 200
\t}}
\thandle {{
\t\troot * {folder / 'hit'}
\t\tfile_server
\t}}
}}
""")
        self.proc: subprocess.Popen | None = None

    @property
    def base(self) -> str:
        return f"https://localhost:{self.port}"

    def frame_in_hit_page(self, entry: str) -> str:
        """Write MTurk's HIT page as far as the study sees it (another site that frames the entry
        link); returns its address."""
        (self.folder / "hit" / "hit.html").write_text(
            f'<!doctype html><title>HIT</title><h1>A HIT</h1>'
            f'<iframe id="q" src="{html.escape(entry)}" width="1000" height="850"></iframe>')
        return f"https://{MTURK_HOST}/hit.html"

    @property
    def root_certificate(self) -> Path:
        return self.data / "caddy" / "pki" / "authorities" / "local" / "root.crt"

    def start(self, timeout_s: float = 30.0) -> None:
        env = {"PATH": os.environ.get("PATH", "/usr/bin:/bin"), "HOME": str(self.folder),
               "XDG_DATA_HOME": str(self.data), "XDG_CONFIG_HOME": str(self.folder / "xdg-config")}
        with (self.folder / "caddy.out").open("w") as out:
            self.proc = subprocess.Popen([self.caddy, "run", "--adapter", "caddyfile", "--config",
                                          str(self.config)], env=env, stdout=out,
                                         stderr=subprocess.STDOUT)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"caddy exited:\n{self.output()}")
            if self.root_certificate.is_file():
                try:
                    trust = ssl.create_default_context(cafile=str(self.root_certificate))
                    httpx.get(f"{self.base}/static/style.css", verify=trust, timeout=2)
                    return
                except httpx.TransportError:
                    pass
            time.sleep(0.1)
        raise RuntimeError(f"caddy did not answer within {timeout_s:.0f} s:\n{self.output()}")

    def output(self) -> str:
        path = self.folder / "caddy.out"
        return path.read_text() if path.is_file() else ""

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


def nss_home(folder: Path, root_certificate: Path, certutil: str) -> Path:
    """A HOME whose NSS database (what Chromium on Linux trusts besides its own roots) trusts
    ``root_certificate`` to issue server certificates."""
    home = folder / "chromium-home"
    db = home / ".pki" / "nssdb"
    db.mkdir(parents=True, exist_ok=True)
    subprocess.run([certutil, "-d", f"sql:{db}", "-N", "--empty-password"], check=True,
                   capture_output=True)
    subprocess.run([certutil, "-d", f"sql:{db}", "-A", "-t", "C,,", "-n", "caddy-local-root",
                    "-i", str(root_certificate)], check=True, capture_output=True)
    return home


def python_command() -> list[str]:
    """What stands for ``/srv/leaderid/venv/bin/leaderid``."""
    return [sys.executable, "-m", "app.cli"]


def executable(path: str) -> str | None:
    """``path`` if it is an executable file, else None (no search of PATH: a path given in
    LEADERID_CADDY that holds nothing must show up as missing)."""
    return path if Path(path).is_file() and os.access(path, os.X_OK) else None
