"""The participant's pages say what a probe study asks: the MTurk preview and the instructions tell
of pushing a live team with a disc (not of videos), a mixed design tells of both, a watch study of
videos only; the task page's trial label follows."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from tests.app.flow import Person
from tests.app.probe_env import probe_env, probe_set
from tests.app.study_env import build_env


@pytest.fixture(scope="module")
def stimuli(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return probe_set(tmp_path_factory.mktemp("probe-pages") / "set")


def text(html: str) -> str:
    return " ".join(re.sub(r"<[^>]+>", " ", html).split())


def pages(app) -> tuple[str, str]:  # noqa: ANN001
    """(the preview, the instructions) as a participant reads them."""
    preview = Person(app).get("", assignmentId="ASSIGNMENT_ID_NOT_AVAILABLE", hitId="HIT1")
    assert preview.status_code == 200
    person = Person(app)
    person.enter_mturk()
    person.consent()
    instructions = person.follow("/instructions")
    assert instructions.status_code == 200
    steps = instructions.text.split('<div class="instructions">', 1)[1].split("</div>", 1)[0]
    return text(preview.text), text(steps)  # the steps (the study file's check questions are its own)


def test_a_probe_study_tells_of_pushing_not_of_videos(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    with probe_env(tmp_path, sqlite_url, stimuli) as env:
        preview, instructions = pages(env.client.app)
    assert "push them with a disc" in preview and "video" not in preview.lower()
    assert "drag it with the mouse" in instructions and "practice trials" in instructions
    assert "The team stops." in instructions and "a replay of the trial" in instructions
    assert "video" not in instructions.lower()


def test_a_mixed_design_tells_each_participant_of_their_own_trials(tmp_path: Path, sqlite_url: str,
                                                                  stimuli: Path) -> None:
    (tmp_path / "mixed").mkdir()
    mixed = build_env(tmp_path / "mixed", sqlite_url, stimuli, extra='\n[factors]\nmode = ["watch", "probe"]\n')
    with mixed.client:
        # Four people fill the four conditions (two watch, two probe), between subjects.
        seen = [pages(mixed.client.app) for _ in range(4)]
    mixed.db.dispose()
    assert all("in some you watch a video of the team" in preview for preview, _ in seen)
    told = sorted("disc" in instructions for _, instructions in seen)
    assert told == [False, False, True, True]
    for _, instructions in seen:
        assert ("Each video shows" in instructions) != ("disc" in instructions)


def test_a_watch_study_tells_of_videos_only(tmp_path: Path, sqlite_url: str, stimuli: Path) -> None:
    watch = build_env(tmp_path, sqlite_url, stimuli)
    with watch.client:
        preview, instructions = pages(watch.client.app)
    watch.db.dispose()
    assert "You will watch" in preview and "disc" not in preview
    assert "Each video shows" in instructions and "disc" not in instructions and "practice videos" in instructions
