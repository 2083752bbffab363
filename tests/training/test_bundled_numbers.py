"""Every number in the READMEs' generated tables is what ``leaderid bundle`` renders from the
committed ``training/bundled/metrics.json``, and the bundled files are the ones it recorded."""

import pytest

from training.pipeline.bundle import (
    ARTIFACTS,
    BLOCK,
    BUNDLED,
    DOCS_FIGURES,
    DOCS_RESULTS,
    README_FILES,
    ROOT,
    bundled_metrics,
    render_readme,
    sha256,
)


def test_readme_tables_equal_the_committed_metrics():
    """The READMEs and the documentation's results pages (``docs/results/*.md``) hold the blocks."""
    metrics = bundled_metrics()
    seen = set()
    assert {ROOT / "README.md", BUNDLED / "README.md"} <= set(README_FILES)
    pages = sorted(DOCS_RESULTS.glob("*.md"))
    assert pages and set(pages) <= set(README_FILES), "every results page is one `leaderid bundle` renders"
    for readme in README_FILES:
        text = readme.read_text()
        blocks = {m.group("name") for m in BLOCK.finditer(text)}
        # A marker the renderer does not match (e.g. an end marker straight after the start) is a
        # block left as typed: every start marker must be one it renders.
        assert text.count("<!-- generated: ") == len(list(BLOCK.finditer(text))), f"{readme}: a malformed block marker"
        assert blocks or readme in pages, f"{readme} has no generated block"
        seen |= blocks
        assert render_readme(text, metrics) == text, f"{readme}: a generated table differs from metrics.json; " \
                                                     "run `leaderid bundle RUN_DIR` instead of editing it"
    assert {"comparison", "findings", "table1", "timings", "segments", "frontier", "artifacts"} <= seen


def test_the_results_pages_show_the_bundled_figures():
    """The site serves only docs/: the frontier figure there is the bundled one, copied by the renderer."""
    for name, source in DOCS_FIGURES.items():
        assert (DOCS_RESULTS / "figures" / name).read_bytes() == source.read_bytes(), \
            f"docs/results/figures/{name} is stale: run `leaderid bundle --readmes-only`"


def test_bundled_artifacts_are_the_ones_recorded():
    metrics = bundled_metrics()
    assert set(metrics["artifacts"]) == set(ARTIFACTS)
    for name in ARTIFACTS:
        assert sha256(BUNDLED / name) == metrics["artifacts"][name], name
    def leaderid(command: str) -> str:  # `python -m app.cli` is `leaderid` (older markers kept its path)
        first, _, rest = command.partition(" ")
        return f"leaderid {rest}" if first.endswith("app/cli.py") else command

    assert leaderid(metrics["made_by"]["command"]).startswith("leaderid bundle")
    stages = ("naive", "adversary", "ours", "cotrained", "robust", "zheng", "table", "evaluation")
    if metrics["budget"].get("imitation"):  # the chain's start for every learned method: part of the one command
        stages = ("imitation", *stages)
    for stage in stages:
        assert leaderid(metrics["stages"][stage]["provenance"]["command"]).startswith("leaderid train all"), stage


def test_render_replaces_only_generated_blocks():
    metrics = bundled_metrics()
    text = ("intro 0.123\n<!-- generated: timings (leaderid bundle; do not edit) -->\nstale 9.99\n"
            "<!-- end generated: timings -->\noutro")
    out = render_readme(text, metrics)
    assert out.startswith("intro 0.123\n") and out.endswith("\noutro") and "stale 9.99" not in out
    with pytest.raises(ValueError, match="not one leaderid renders"):
        render_readme(text.replace("timings", "nonsense"), metrics)


def test_timings_count_the_evaluation_units_every_process_ran():
    """The evaluation's units run in several processes at once: the CPU work adds their seconds, not
    the evaluation stage's (one process's wall clock), and the wall clock is set beside work / processes."""
    from training.report.tables import timings

    run = {"seed": 0, "stages": {"naive": {"seconds": 600.0}, "evaluation": {"seconds": 300.0}},
           "evaluation": {"naive": {"top": {"seconds": 250.0, "observe": {"set_observer": {"train_seconds": 200.0}}},
                                    "region": {"seconds": 350.0, "observe": {"set_observer": {"train_seconds": 90.0}}}}},
           "wall": {"seconds": 1200.0, "processes": 2}}
    lines = timings([run])
    assert "| evaluation | 300 s (2 units, 600 CPU-s) |" in lines
    assert lines[lines.index("| evaluation | 300 s (2 units, 600 CPU-s) |") + 1].endswith(
        "| 250–350 s (SetObserver 90–200 s) |")
    assert "| **CPU work** (the stages, the evaluation's units summed) | 20.0 min |" in lines
    assert lines[-1].endswith("20.0 min, 2 process(es); CPU work / processes 10.0 min |")
    # A run whose units did not record their seconds counts the evaluation stage's.
    del run["evaluation"]["naive"]["top"]["seconds"], run["evaluation"]["naive"]["region"]["seconds"]
    assert "| **CPU work** (the stages, the evaluation's units summed) | 15.0 min |" in timings([run])


def test_a_timed_chain_is_compared_again_with_the_figures_bundled_later():
    """``bundle RUN`` after ``bundle --timing``: each timed chain's ``same_figures`` is recomputed
    against the newly bundled evaluation, from the digests the entry keeps."""
    from training.pipeline.bundle import _compare, _digest

    row = {"task": {"success_rate": 0.9}, "seconds": 12.0}
    evaluation = {"naive": {"top": row}}
    entry = _compare({"figures": {"naive": {"top": _digest({**row, "seconds": 99.0})}}}, evaluation)
    assert entry["same_figures"] is True  # times differ, figures do not
    changed = {"naive": {"top": {**row, "task": {"success_rate": 0.8}}}}
    assert _compare(entry, changed)["same_figures"] is False
    # An entry recorded before the digests keeps its verdict only while the bundled figures stay the same.
    legacy = {"same_figures": True}
    assert _compare(legacy, evaluation, before={"naive": {"top": {**row, "seconds": 1.0}}})["same_figures"] is True
    assert "same_figures" not in _compare(legacy, changed, before=evaluation)
