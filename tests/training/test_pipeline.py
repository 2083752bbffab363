"""The smoke pipeline runs end to end, resumes, and the report names every method."""

import json

import pytest

from training.pipeline import METHODS, run_pipeline
from training.report import NAMES, write_report


def _zheng_available() -> bool:
    try:
        import training.zheng_ga  # noqa: F401
    except ModuleNotFoundError:
        return False
    return True


@pytest.mark.slow
def test_smoke_pipeline_and_report(tmp_path):
    skip_zheng = not _zheng_available()
    run = run_pipeline(tmp_path / "run", "smoke", seed=0, threads=1, skip_zheng=skip_zheng)
    for stage in ("naive", "adversary", "table", "ours", "cotrained", "evaluation"):
        assert (run / stage / "stage.json").is_file(), stage
    evaluation = json.loads((run / "evaluation" / "stage.json").read_text())["result"]
    expected = [m for m in METHODS if not (skip_zheng and m == "zheng")]
    assert sorted(evaluation) == sorted(expected)
    for row in evaluation.values():
        assert 0.0 <= row["frozen_adversary_accuracy"] <= 1.0
        assert 0.0 <= row["fresh_adversary_accuracy"] <= 1.0
        assert set(row["observers"]) >= {"furthest_ahead", "moves_first"}
    # Resuming a finished pipeline skips every stage and changes nothing.
    before = (run / "ours" / "checkpoint.pt").read_bytes()
    run_pipeline(run, "smoke", seed=0, threads=1, skip_zheng=skip_zheng)
    assert (run / "ours" / "checkpoint.pt").read_bytes() == before
    report = write_report([run]).read_text()
    for m in expected:
        assert NAMES[m] in report
    assert (run / "report" / "rewards.png").is_file()
    assert "Table I" in report and (run / "report" / "team_size.png").is_file()


def test_resume_refuses_another_budget(tmp_path):
    (tmp_path / "pipeline.json").write_text(json.dumps({"budget_name": "default", "seed": 0}))
    with pytest.raises(ValueError, match="budget 'default'"):
        run_pipeline(tmp_path, "smoke", seed=0)
    with pytest.raises(ValueError, match="unknown budget"):
        run_pipeline(tmp_path / "x", "huge")
