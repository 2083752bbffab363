"""The tutorial works as written: its study file and its commands are read from
docs/tutorial/first-study.md itself and run on a fresh data folder.

Only the rendering is replaced: the videos are the site tests' small fake set (tests/app/fakeset.py),
put where ``leaderid serve`` looks for the study's set, so the run takes seconds instead of the
minutes of rendering. The participant's part is played over HTTP against the real server, as a
browser would, and so is the researcher's sign-in to the monitor.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tomllib
from pathlib import Path

import httpx
import pytest

from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person
from tests.app.live_server import ServeProcess, serve_environ
from tests.app.researcher_client import FORM
from tests.docs.pages import ROOT, SHELL, blocks, shell_commands, words_of

PAGE = ROOT / "docs" / "tutorial" / "first-study.md"


class LivePerson(Person):
    """The scripted participant of the HTTP tests, against a served site instead of a TestClient."""

    def __init__(self, base: str, slug: str) -> None:
        self.client = httpx.Client(base_url=base, timeout=30)
        self.slug, self.base, self.csrf = slug, f"/study/{slug}", None


def tutorial() -> tuple[dict[str, str], list[list[str]]]:
    """The page's files (```toml title="NAME"``` blocks) and its ``leaderid`` commands, in order."""
    files, commands = {}, []
    for block in blocks(PAGE):
        title = re.search(r'title="([^"]+)"', block.info)
        if block.language == "toml" and title:
            files[title.group(1)] = block.text + "\n"
        elif block.language in SHELL:
            commands += [words_of(c) for c in shell_commands(block.text)]
    return files, commands


def _fake_set(data: Path, study: dict) -> None:
    video = study.get("video", {})
    write_fake_stimulus_set(data / "stimuli" / study["name"], tuple(study["conditions"]),
                            demos=study.get("demos", 3), trials=study.get("trials", 50),
                            n_agents=study.get("n_agents", 6), seconds=video.get("seconds", 5.0),
                            formats=tuple(video.get("formats", ["mp4"])))


def _participant(base: str, study: dict) -> str:
    """Consent, instructions, every video, questionnaire; returns the completion page."""
    person = LivePerson(base, study["name"])
    assert person.start_direct().status_code == 303
    assert person.consent(study["consent"]["version"]).status_code == 303
    check = study["comprehension"][0]
    csrf = person.page_csrf("/instructions")
    assert person.post_form("/instructions", {"csrf_token": csrf, f"q_{check['key']}":
                                              str(check["answer"])}).status_code == 303
    person.page_csrf("/task")
    answers = person.play_all(choice=2)
    assert len(answers) == study["demos"] + study["trials"]
    questionnaire_key = study["questionnaire"][0]["key"]
    csrf = person.page_csrf("/questionnaire")
    done = person.client.post(f"{person.base}/questionnaire", follow_redirects=True,
                              data={"csrf_token": csrf, f"a_{questionnaire_key}": "It moved first."})
    assert done.status_code == 200, done.text[:500]
    return done.text


def _monitor(base: str, token: str, slug: str) -> str:
    # The first view builds the monitor's snapshot (in a worker process): slow on a loaded machine.
    with httpx.Client(base_url=base, timeout=180) as client:
        form = FORM.search(client.get("/researcher/sign-in").text).group(1)
        signed = client.post("/researcher/sign-in", data={"form_token": form, "token": token})
        assert signed.status_code == 303, signed.text[:300]
        page = client.get(f"/researcher/studies/{slug}")
        assert page.status_code == 200, page.text[:300]
        return page.text


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_tutorial_runs_as_written(tmp_path: Path) -> None:
    files, commands = tutorial()
    assert "first-study.toml" in files and commands, "the tutorial lost its study file or commands"
    for name, text in files.items():
        (tmp_path / name).write_text(text, encoding="utf-8")
    study = tomllib.loads(files["first-study.toml"])
    slug = study["name"]
    data = tmp_path / "data"  # the default data folder of a command run in tmp_path
    _fake_set(data, study)
    environ = serve_environ(data)
    served: ServeProcess | None = None
    saw = set()
    try:
        for words in commands:
            command = words[1] if len(words) > 1 else ""
            if command == "serve":
                served = ServeProcess(tmp_path, words[2:], environ)
                served.start(timeout_s=240)  # a loaded machine starts slowly
                output = served.output()
                link = re.search(r"participant link : (\S+)", output).group(1)
                assert link == f"{served.base}/study/{slug}", output
                token = re.search(r"development token (\S+)", output).group(1)
                assert token == (data / "researcher_token").read_text().strip()
                end = _participant(served.base, study)
                assert study["completion"]["prefix"] in end, end[:500]
                monitor = _monitor(served.base, token, slug)
                assert "Participants by status" in monitor
                saw.add("serve")
                continue
            run = subprocess.run([sys.executable, "-m", "app.cli", *words[1:]], cwd=tmp_path,
                                 env=environ, capture_output=True, text=True, timeout=240)
            assert run.returncode == 0, f"`{' '.join(words)}` failed:\n{run.stdout}\n{run.stderr}"
            saw.add(command)
    finally:
        if served is not None:
            served.stop()
    assert {"serve", "export"} <= saw, saw
    # Every export file the page names is there, and the figure is a PNG.
    text = PAGE.read_text(encoding="utf-8")
    out = next(w[w.index("--out") + 1] for w in commands if len(w) > 1 and w[1] == "export")
    named = set(re.findall(r"`([\w-]+\.(?:csv|png))`", text.split("## 6. Export", 1)[1]))
    without_ai = named - {"human-vs-ai.csv", "human-vs-ai.png"}
    assert without_ai, "the export section names no file"
    for name in without_ai:
        assert (tmp_path / out / name).is_file(), f"the tutorial names {name}; the export has no such file"
    assert (tmp_path / out / "human-study.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (tmp_path / out / "trials.csv").read_text(encoding="utf-8").strip().splitlines()
    assert len(rows) == 1 + study["demos"] + study["trials"]  # header, then this participant's answers
