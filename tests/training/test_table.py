"""Table I trains every architecture in the paper's and the improved settings on the same test sets."""

import csv

import pytest

from sim.episodes import load_episodes
from training.adversary.table import TableConfig, setting_config, write_table


def test_settings_are_the_papers_and_ours():
    cfg = TableConfig()
    paper, n_paper, layout_paper = setting_config("paper", "lstm", cfg)
    assert (paper.epochs, paper.batch_size, paper.lr, paper.lr_decay, n_paper, layout_paper) == (200, 20, 5e-3, 0.99, 1000, "swap")
    assert paper.patience >= paper.epochs  # no early stopping in the authors' setting
    improved, n_improved, layout = setting_config("improved", "lstm", cfg)
    assert (improved.batch_size, n_improved, layout, improved.mirror, improved.permute_slots) == (50, 4000, "shuffle", True, True)
    assert not setting_config("improved", "scalable_lstm", cfg)[0].permute_slots
    with pytest.raises(ValueError, match="unknown table setting"):
        setting_config("huge", "lstm", cfg)


@pytest.mark.slow
def test_write_table_rows_and_data(tmp_path):
    cfg = TableConfig(controllers=("scripted_pd",), test_episodes=20, epochs=2, team_sizes=(4, 6), scale=0.02)
    summary = write_table(tmp_path, cfg, progress=False)
    rows = summary["rows"]
    assert [(r["setting"], r["model"]) for r in rows] == [
        ("—", "random"), ("paper", "lstm"), ("paper", "cnn"), ("paper", "scalable_lstm"),
        ("improved", "lstm"), ("improved", "cnn"), ("improved", "scalable_lstm")]
    for r in rows:
        assert r["test_episodes"] == 20
    assert {r["train_episodes"] for r in rows if r["setting"] == "paper"} == {20}
    assert {r["train_episodes"] for r in rows if r["setting"] == "improved"} == {80}
    paper_data = load_episodes(tmp_path / "runs" / "scripted_pd__paper__lstm" / "train.npz")
    assert paper_data.scenario().display_layout == "swap" and paper_data.scenario().top_goal_share == 0.5
    with open(tmp_path / "table.csv") as fh:
        assert len(list(csv.DictReader(fh))) == len(rows)
    md = (tmp_path / "table.md").read_text()
    assert "| LSTM | paper |" in md and "| LSTM | improved |" in md
    assert summary["provenance"]["command"]
