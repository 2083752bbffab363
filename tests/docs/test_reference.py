"""The reference pages are what the code generates: stale pages fail, and ``--check`` names them."""

from __future__ import annotations

import shutil
from pathlib import Path

from app import cli
from app.docs_reference.pages import PAGES, REFERENCE_DIR, render_all, stale_pages, write_all
from tests.docs.pages import ROOT


def test_committed_reference_pages_are_what_the_code_generates():
    stale = stale_pages(ROOT, cli)
    assert stale == [], (f"stale generated pages: {', '.join(stale)}; run `leaderid docs reference` "
                         f"and commit them")


def _copy(tmp_path: Path) -> Path:
    """A repository root in ``tmp_path`` whose reference pages are up to date."""
    shutil.copy(ROOT / "mkdocs.yml", tmp_path / "mkdocs.yml")
    write_all(tmp_path, cli)
    return tmp_path


def test_check_names_the_stale_page_and_writing_fixes_it(tmp_path, capsys):
    root = _copy(tmp_path)
    page = root / REFERENCE_DIR / "study-file.md"
    page.write_text(page.read_text(encoding="utf-8").replace("| `video.fps` |", "| `video.fsp` |"),
                    encoding="utf-8")
    (root / REFERENCE_DIR / "settings.md").unlink()
    assert cli.main(["docs", "reference", "--check", "--root", str(root)]) == 1
    out = capsys.readouterr().out
    assert "stale: docs/reference/study-file.md" in out
    assert "stale: docs/reference/settings.md" in out
    assert "cli.md" not in out
    assert cli.main(["docs", "reference", "--root", str(root)]) == 0
    assert cli.main(["docs", "reference", "--check", "--root", str(root)]) == 0


def test_outside_a_repository_it_says_where_to_run(tmp_path, capsys):
    assert cli.main(["docs", "reference", "--root", str(tmp_path)]) == 2
    assert "mkdocs.yml" in capsys.readouterr().err
    assert not (tmp_path / "docs").exists()


def test_the_reference_covers_every_command_key_setting_and_column():
    from app.docs_reference.exports_page import FILES
    from app.docs_reference.settings_page import setting_env_names
    from app.docs_reference.study_page import study_keys

    pages = render_all(cli)
    for entry in cli.TREE:
        assert f"## `leaderid {entry.path}`" in pages["cli.md"], entry.path
    for key in study_keys():
        page = pages["study-file.md"]
        assert f"`{key}`" in page or f"`[{key}]`" in page or f"`[[{key}]]`" in page, key
    for name in setting_env_names():
        assert f"`{name}`" in pages["settings.md"], name
    for name, columns, _ in FILES:
        for column in columns():
            assert f"`{column.name}`" in pages["exports.md"], (name, column.name)
    assert set(PAGES) | {"index.md"} == set(pages)
    assert "::: sim.physics" in pages["python-sim.md"]
    assert "/study/{slug}/api/trials/{trial_token}/answer" in pages["participant-api.md"]


def test_every_export_file_and_header_is_on_the_page(tmp_path, sqlite_url, fake_set):
    """A real export of the test study: each file it writes, with its header, is in the reference."""
    import csv

    from app.docs_reference.exports_page import columns_of
    from app.researcher.exports import collect, write_export
    from app.storage.models import utcnow
    from tests.app.research_env import roomy, simulate

    with roomy(tmp_path, sqlite_url, fake_set) as env:
        simulate(env, completed=2)
        with env.db.read() as session:
            export = collect(session, env.study, env.settings.secret(), utcnow())
        written = write_export(export, tmp_path / "export", plots=False)
    questions = [f"q_{q.key}" for q in env.study.definition.questionnaire]
    for path in written:
        with path.open(newline="", encoding="utf-8") as f:
            header = next(csv.reader(f))
        expected = columns_of(path.name)
        if path.name == "participants.csv":
            expected = [c for c in expected if c != "q_KEY"] + questions
        assert header == expected, path.name
