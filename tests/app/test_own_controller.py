"""The example package of docs/examples/leaderid-example-controller as a study condition and on the
command line, without editing leaderid: its videos are built from it, a participant is shown them,
the site re-rolls its episodes exactly, and ``leaderid evaluate --controller pkg.mod:attr`` runs
it. And a condition's stored name fits the database (a long checkpoint path on PostgreSQL)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from sqlalchemy import select

from app.storage.models import Condition, Study
from app.study.definition import load_study_definition
from app.study.stimulus_set import load_stimulus_set
from app.study.store import StudyContext, sync_study
from tests.app.fakeset import write_fake_stimulus_set
from tests.app.flow import Person, media_file
from tests.app.study_env import definition_error, env_for_file, write_study_file
from training import controller_refs as refs

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "docs" / "examples" / "leaderid-example-controller"
REFERENCE = "leaderid_example_controller.team:HuddleTeam"


@pytest.fixture
def example_on_path(monkeypatch: pytest.MonkeyPatch) -> None:
    """The example importable here and in the processes the stimulus builder spawns."""
    monkeypatch.syspath_prepend(str(EXAMPLE))
    monkeypatch.setenv("PYTHONPATH", str(EXAMPLE))
    monkeypatch.setenv(refs.ALIASES_ENV, "{}")


def _study(tmp_path: Path, conditions: str, extra: str = "") -> Path:
    path = write_study_file(tmp_path / "study.toml", tmp_path, conditions=conditions, extra=extra)
    path.write_text("\n".join(line for line in path.read_text().splitlines()
                              if not line.startswith("stimuli =")) + "\n")
    return path


@pytest.mark.slow
@pytest.mark.timeout(600)
def test_the_example_package_runs_as_a_study_condition(tmp_path: Path, example_on_path,
                                                       monkeypatch: pytest.MonkeyPatch) -> None:
    from app import server
    from app.settings import Settings
    from app.study.artifacts import reroll_episode

    study_file = _study(tmp_path, f'[{{ name = "huddle", controller = "{REFERENCE}" }}]',
                        extra='\n[video]\nsize = 96\nseconds = 2.0\nfps = 10\nformats = ["mp4"]\n')
    settings = Settings(_env_file=None, data_dir=tmp_path / "data", study_files=[study_file],
                        secret_key="test-secret-key", researcher_token="test-researcher-token")
    db, (definition,) = server.prepare(settings, progress=False)
    db.dispose()
    assert definition.conditions == ("huddle",)
    assert definition.controllers == {"huddle": REFERENCE}
    root = tmp_path / "data" / "stimuli" / "test-study"
    stimuli = load_stimulus_set(root)
    assert {e.algorithm for e in stimuli.entries} == {"huddle"}
    url = settings.resolved_database_url()
    env = env_for_file(tmp_path, url, study_file, root)
    with env.db.read() as session:
        (name,) = session.scalars(select(Condition.algorithm)).all()
        record = session.scalar(select(Study.definition))
    assert name == "huddle"
    assert record["definition"]["controllers"] == {"huddle": REFERENCE}

    with env.client:
        person = Person(env.client.app)
        person.begin()
        trial = person.trial().json()["trial"]
        video = person.client.get(trial["video"]["mp4"])
        assert video.status_code == 200
        file = media_file(trial["video"]["mp4"])
        assert video.content == (root / "media" / file).read_bytes()
    env.db.dispose()
    # The site re-rolls a stimulus's episode from its seed (the AI comparison, probe trials): the
    # example team gives the same leader again.
    for entry in stimuli.entries:
        again = reroll_episode("huddle", entry.n_agents, entry.seed)
        # (the stimulus numbers the display slots with its own labels)
        assert entry.labels[again.leader_slot] == entry.leader_label
        assert again.success == entry.success


@pytest.mark.slow
@pytest.mark.timeout(300)
def test_evaluate_and_the_examples_own_tests(tmp_path: Path) -> None:
    env = {**__import__("os").environ, "PYTHONPATH": f"{EXAMPLE}:{ROOT}"}
    done = subprocess.run([sys.executable, "-m", "app.cli", "evaluate", "--controller", REFERENCE,
                           "--episodes", "4", "--json"], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=240)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout.strip().splitlines()[-1])
    assert result["controller"] == REFERENCE and result["episodes"] == 4
    tests = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
                            str(EXAMPLE / "tests")], cwd=EXAMPLE, env=env, capture_output=True,
                           text=True, timeout=240)
    assert tests.returncode == 0, tests.stdout[-2000:] + tests.stderr[-2000:]


def test_a_long_checkpoint_path_gets_a_short_stored_name(tmp_path: Path, db_url: str,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    """On PostgreSQL a condition name over 64 characters would not fit its column; a path's '/'
    would read as factor levels. The condition is stored under a short name, the record keeps the
    path."""
    monkeypatch.setenv(refs.ALIASES_ENV, "{}")
    checkpoint = tmp_path / ("seed-1-" * 12) / "ours" / "checkpoint.pt"
    checkpoint.parent.mkdir(parents=True)
    checkpoint.write_bytes(b"not loaded by this test")
    name = refs.stored_name(str(checkpoint))
    stimuli = tmp_path / "stimuli"
    write_fake_stimulus_set(stimuli, ("scripted_pd", name), demos=1, trials=2)
    study_file = write_study_file(tmp_path / "study.toml", stimuli,
                                  conditions=f'["scripted_pd", "{checkpoint}"]')
    definition = load_study_definition(study_file)
    assert len(str(checkpoint)) > 64 and definition.conditions == ("scripted_pd", name)
    from app.storage.db import Database

    db = Database(db_url)
    try:
        with db.write() as session:
            study = StudyContext.from_row(sync_study(session, definition, load_stimulus_set(stimuli)))
        assert [n for _, n in study.conditions] == ["scripted_pd", name]
        assert study.definition.controllers == {name: str(checkpoint)}
    finally:
        db.dispose()


def test_bad_controller_conditions_say_what_is_wrong(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv(refs.ALIASES_ENV, "{}")
    cases = {
        '["scripted_pd", "no_such_team.policy:controller"]':
            "no module named 'no_such_team.policy' can be imported",
        f'[{{ name = "ours/high", controller = "{REFERENCE}" }}]': "cannot name a condition",
        f'[{{ name = "a", controller = "{REFERENCE}" }}, {{ name = "a", controller = "tests:x" }}]':
            "the name 'a' is given to two controllers",
        '[{ nom = "a", controller = "x:y" }]': "unknown key nom",
        f'["{tmp_path}/missing/checkpoint.pt"]': "no checkpoint file at",
    }
    for conditions, message in cases.items():
        assert message in definition_error(_study(tmp_path, conditions)), conditions
    path = _study(tmp_path, '["scripted_pd"]', extra=f'\n[controllers]\nextra = "{REFERENCE}"\n')
    assert "controllers: 'extra' is not one of the conditions" in definition_error(path)


def test_the_how_to_pages_study_snippet_loads(tmp_path: Path, example_on_path,
                                              monkeypatch: pytest.MonkeyPatch) -> None:
    """docs/how-to/own-controller.md's conditions, with the example installed (its entry point's
    metadata on sys.path), load into the names the page says."""
    import tomllib

    import yaml

    from app.docs_reference.study_page import base_study
    from tests.docs.pages import blocks
    from tests.docs.test_names import overlay

    info = tmp_path / "leaderid_example_controller-0.1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: leaderid-example-controller\n"
                                   "Version: 0.1.0\n")
    points = tomllib.loads((EXAMPLE / "pyproject.toml").read_text())["project"]["entry-points"]
    (info / "entry_points.txt").write_text("[leaderid.controllers]\n" + "".join(
        f"{name} = {value}\n" for name, value in points["leaderid.controllers"].items()))
    monkeypatch.syspath_prepend(str(tmp_path))
    page = ROOT / "docs" / "how-to" / "own-controller.md"
    (snippet,) = [b for b in blocks(page) if 'title="huddle.toml"' in b.info]
    study = tmp_path / "huddle.yaml"
    study.write_text(yaml.safe_dump(overlay(base_study(), tomllib.loads(snippet.text))))
    definition = load_study_definition(study)
    assert definition.conditions == ("scripted_pd", "example-huddle", "huddle")
    assert definition.controllers == {"huddle": REFERENCE}
    assert refs.stored_name(REFERENCE) in page.read_text()
    from training.controllers import load_controller

    assert load_controller("example-huddle").name == "example-huddle"
