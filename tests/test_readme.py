"""The README is a newcomer's page: short, its quick start as it always was, its pictures there, its
results table the generated one, and its links pointing at pages that exist."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()


def test_the_readme_is_at_most_200_lines():
    assert len(README.splitlines()) <= 200


def test_the_quick_start_commands_are_unchanged():
    assert "pip install torch==2.13.0 -e . && leaderid serve" in README
    assert 'pip install torch==2.13.0 -e ".[test]" && python -m pytest -rs' in README


def test_every_picture_and_link_of_the_readme_exists():
    targets = re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", README)
    local = [t for t in targets if not re.match(r"^[a-z]+://", t)]
    assert any(t.endswith(".png") for t in local), "the README shows its pictures"
    missing = [t for t in local if not (ROOT / t).exists()]
    assert not missing, f"the README links to files that do not exist: {missing}"


def test_the_results_table_is_the_generated_one_with_its_seeds():
    block = re.search(r"<!-- generated: headline \(leaderid bundle; do not edit\) -->\n(.*?)\n<!-- end generated: "
                      r"headline -->", README, re.S)
    assert block, "the headline results table is generated (leaderid bundle)"
    assert re.match(r"Seeds? \d", block.group(1)), "it names its seeds"
