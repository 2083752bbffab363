"""``train all`` with an imitation stage and PPO segments (the bundled budget's chain), on a tiny budget."""

import dataclasses
import json

import pytest
import torch

from training.pipeline import train_all
from training.pipeline.segments import INIT_VALUE_WARMUP, choice_rank, segment_dirs
from training.team.ppo import PPOConfig


def _chain_budget():
    return dataclasses.replace(
        train_all.BUDGETS["smoke"], imitation={"episodes": 20, "rounds": 1, "round_episodes": 10, "epochs": 1},
        lrs=(1e-3, 3e-4), naive_lrs=(1e-3,), ours_hiding_target=0.2, ours_hiding_weight=10.0)


def _state(path):
    return torch.load(path, map_location="cpu", weights_only=False)["state_dict"]


def test_segment_dirs(tmp_path):
    assert segment_dirs(tmp_path, ()) == [(tmp_path, None)]
    assert segment_dirs(tmp_path, (1e-3, 3e-4)) == [(tmp_path / "segment1", 1e-3), (tmp_path / "segment2", 3e-4)]


@pytest.mark.slow
def test_chain_from_imitation_in_segments_resumes(tmp_path, monkeypatch):
    monkeypatch.setitem(train_all.BUDGETS, "chain", _chain_budget())
    run = train_all.run_pipeline(tmp_path / "run", "chain", seed=0, threads=1, skip_zheng=True, skip_robust=True,
                                 stop_after="imitation")
    imitation = run / "imitation" / "checkpoint.pt"
    # Mark the imitated weights (the tiny imitation barely moves its seed's fresh weights, which a
    # stage that forgot its start would also begin from): every later stage must start from these.
    payload = torch.load(imitation, map_location="cpu", weights_only=True)
    payload["state_dict"] = {k: v + 0.5 if v.is_floating_point() else v for k, v in payload["state_dict"].items()}
    torch.save(payload, imitation)
    run = train_all.run_pipeline(run, "chain", seed=0, threads=1, skip_zheng=True, skip_robust=True, stop_after="cotrained")
    assert json.loads((run / "imitation" / "stage.json").read_text())["result"]["metrics"]["eval"]
    # Naive MARL: its one segment starts from the imitated followers (value heads warmed up first).
    naive = json.loads((run / "naive" / "segment1" / "segment.json").read_text())
    assert naive["start"] == str(imitation) and naive["lr"] == 1e-3
    assert not (run / "naive" / "segment2").exists()
    assert json.loads((run / "naive" / "segment1" / "config.json").read_text())["value_warmup"] == INIT_VALUE_WARMUP
    # Ours: two segments, the second from the first's checkpoint at the second learning rate, and
    # from the λ_μ the first one ended with; the stage's files are those of the segment that validated best.
    ours = run / "ours"
    first, second = (json.loads((ours / f"segment{i}" / "segment.json").read_text()) for i in (1, 2))
    assert first["start"] == str(imitation) and second["start"] == str(ours / "segment1" / "checkpoint.pt")
    assert json.loads((ours / "segment2" / "config.json").read_text())["lr"] == 3e-4
    assert first["hiding"]["lambda_start"] == 10.0
    assert second["hiding"]["lambda_start"] == first["hiding"]["lambda_final"] != 10.0  # the target moved it
    result = json.loads((ours / "stage.json").read_text())["result"]
    validations = [json.loads((ours / f"segment{i}" / "metrics.json").read_text())["selection"]["kept_mean_success"]
                   for i in (1, 2)]
    assert [s["validation"] for s in result["metrics"]["segments"]] == validations
    # each segment's weights measured again on the segment-choice episodes; the better one kept
    choices = [json.loads((ours / f"segment{i}" / "segment.json").read_text())["choice"] for i in (1, 2)]
    assert all(c["seed"] == 56_000 and c["episodes_per_goal_set"] == 1000 and 0 <= c["region"] <= 1 for c in choices)
    assert [s["choice"] for s in result["metrics"]["segments"]] == choices
    kept = 1 if choice_rank(choices[0]) > choice_rank(choices[1]) else 2
    assert result["metrics"]["kept_segment"] == kept
    assert (ours / "checkpoint.pt").read_bytes() == (ours / f"segment{kept}" / "checkpoint.pt").read_bytes()
    assert result["metrics"]["frames"] == first["frames"] + second["frames"]
    assert result["hiding_weight"] == (first, second)[kept - 1]["hiding"]["lambda_final"]
    assert (ours / "learning_curve.png").stat().st_size > 5_000
    # The (marked) imitated weights are where the chain started: segment 1 is far nearer them than fresh ones.
    from training.team.policy import TeamPolicy

    imitated, seg1 = _state(imitation), _state(ours / "segment1" / "checkpoint.pt")
    torch.manual_seed(0)
    fresh = TeamPolicy().state_dict()
    common = [k for k in imitated if k in seg1 and k in fresh and imitated[k].shape == seg1[k].shape]

    def distance(a, b):
        return sum(float((a[k].float() - b[k].float()).norm()) for k in common)

    assert common and distance(imitated, seg1) < 0.2 * distance(imitated, fresh)
    # Co-trained: the second segment goes on with the adversary the first one ended with.
    co = run / "cotrained"
    co_kept = json.loads((co / "stage.json").read_text())["result"]["metrics"]["kept_segment"]
    assert (co / "adversary.pt").read_bytes() == (co / f"segment{co_kept}" / "adversary.pt").read_bytes()
    assert (co / "checkpoint.pt").read_bytes() == (co / f"segment{co_kept}" / "checkpoint.pt").read_bytes()
    history = json.loads((co / "adversary_history.json").read_text())
    assert len(history) == sum(len(json.loads((co / f"segment{i}" / "adversary_history.json").read_text())) for i in (1, 2))
    # Resuming: a finished segment is kept, an unfinished one is trained again.
    kept = (ours / "segment1" / "checkpoint.pt").stat().st_mtime_ns
    (ours / "stage.json").unlink()
    (ours / "segment2" / "segment.json").unlink()
    (ours / "segment2" / "stray").write_text("left by a killed process")
    train_all.run_pipeline(run, "chain", seed=0, threads=1, skip_zheng=True, skip_robust=True, stop_after="ours")
    assert (ours / "segment1" / "checkpoint.pt").stat().st_mtime_ns == kept
    assert (ours / "segment2" / "segment.json").is_file() and not (ours / "segment2" / "stray").exists()
    assert (ours / "stage.json").is_file()


def test_a_resumed_chain_is_timed_by_its_segments_and_its_last_start(tmp_path):
    """A segmented stage resumed after some segments finished counts every segment's seconds, and the
    wall clock (last start → evaluation done) counts the processes of that start only."""
    from training.report.markdown import load_run

    run = tmp_path / "run"

    def marker(stage, **info):
        (run / stage).mkdir(parents=True)
        (run / stage / "stage.json").write_text(json.dumps({"stage": stage, "result": {}, **info}))

    run.mkdir()
    (run / "pipeline.json").write_text(json.dumps({"budget_name": "bundled", "budget": {}, "seed": 0, "started_at": 1000.0}))
    marker("robust", seconds=500.0, process=1, finished_at=900.0)  # before the restart
    marker("naive", seconds=1.0, process=3, finished_at=1001.0,
           result={"metrics": {"segments": [{"seconds": 600.0}, {"seconds": 450.5}]}})
    marker("ours", seconds=700.0, process=4, finished_at=1800.0)
    marker("evaluation", seconds=200.0, process=3, finished_at=2000.0)
    info = load_run(run)
    assert info["stages"]["naive"]["seconds"] == 1050.5 and info["stages"]["robust"]["seconds"] == 500.0
    assert info["wall"] == {"seconds": 1000.0, "processes": 2}


def test_segments_table_counts_frames_and_shows_lambda_only_where_it_adapted():
    from training.report.tables import segments_table

    ev = {f"n{n}_{gs}": {"success_rate": 0.5 + 0.1 * i} for i, (n, gs) in
          enumerate((n, gs) for n in (6, 12) for gs in ("region", "top"))}
    stages = {"naive": {"seconds": 1.0},  # one run, no segments: no rows
              "ours": {"seconds": 2.0, "segments": [
                  {"segment": 1, "lr": 1e-3, "seconds": 10.0, "frames": 2_000_000, "eval": ev,
                   "hiding": {"lambda_start": 10.0, "lambda_final": 3.14159}},
                  {"segment": 2, "lr": 3e-4, "seconds": 12.0, "frames": 2_000_000, "eval": {}}]}}
    lines = segments_table(stages)
    assert lines[2] == "| Ours | 1 | 0.001 | 2M | 10.00 → 3.14 | — | — | 0.500 / 0.600 | 0.700 / 0.800 | 10 |"
    assert lines[3] == "| Ours | **2** | 0.0003 | 4M | — | — | — | — / — | — / — | 12 |"  # an older chain: its last one kept
    stages["ours"]["kept_segment"] = 1
    stages["ours"]["segments"][0]["validation"] = 0.9125
    stages["ours"]["segments"][0]["choice"] = {"region": 0.9614, "top": 0.95, "mean": 0.9557}
    lines = segments_table(stages)
    assert lines[2].startswith("| Ours | **1** | 0.001 | 2M | 10.00 → 3.14 | 0.912 | 0.961 / 0.950 |")
    assert lines[3].startswith("| Ours | 2 |")
    assert segments_table({"naive": {"seconds": 1.0}}) == []


def _fake_segments(monkeypatch, validations):
    """A ``train_one`` that writes a segment's files, with the given checkpoint-selection validations."""
    from training.team import stage

    monkeypatch.setattr(stage, "initial_policy", lambda path: path)
    monkeypatch.setattr(stage, "plot_learning_curve", lambda history, path, title: path)
    starts = []

    def train_one(folder, cfg, policy, previous):
        i = int(folder.name.removeprefix("segment"))
        starts.append(policy)
        folder.mkdir(parents=True)
        (folder / "checkpoint.pt").write_text(f"weights {i}")
        (folder / "history.json").write_text(json.dumps([{"frames": 10}]))
        metrics = {"frames": 10, "eval": {"i": i}, "selection": {"kept_mean_success": validations[i - 1]}}
        (folder / "metrics.json").write_text(json.dumps(metrics))
        return metrics

    return train_one, starts


def test_the_stage_keeps_the_segment_that_succeeds_best_on_the_choice_episodes(tmp_path, monkeypatch):
    """Whatever order the choice scores come in, the stage's checkpoint and metrics are the segment's
    whose worse goal set succeeds best on the segment-choice episodes (then the better mean, then the
    later one), not the one whose checkpoint selection peaked highest; every segment is listed with both."""
    from training.pipeline import segments as seg

    validations = (0.99, 0.90, 0.91)  # the first segment's selection peaked highest: it must not decide
    for choices, kept in (((0.90, 0.95, 0.93), 2), ((0.97, 0.95, 0.93), 1), ((0.90, 0.93, 0.93), 3)):
        stage_dir = tmp_path / "_".join(map(str, choices))
        train_one, starts = _fake_segments(monkeypatch, validations)
        measured = []

        def score(folder, choices=choices, measured=measured):
            i = int(folder.name.removeprefix("segment"))
            measured.append(i)
            return {"region": choices[i - 1] + 0.01, "top": choices[i - 1] - 0.01, "mean": choices[i - 1]}

        metrics = seg.run_segments(stage_dir, PPOConfig(), (1e-3, 3e-4, 3e-4), None, train_one, score=score)
        assert metrics["kept_segment"] == kept and metrics["eval"] == {"i": kept} and metrics["frames"] == 30
        assert [s["validation"] for s in metrics["segments"]] == list(validations)
        assert [s["choice"]["mean"] for s in metrics["segments"]] == list(choices)
        assert (stage_dir / "checkpoint.pt").read_text() == f"weights {kept}"
        # each segment still starts from the one before it, kept or not
        assert starts == [None, str(stage_dir / "segment1" / "checkpoint.pt"), str(stage_dir / "segment2" / "checkpoint.pt")]
        # measured once each: the choice is stored with the segment, and a resumed stage reads it back
        again = seg.run_segments(stage_dir, PPOConfig(), (1e-3, 3e-4, 3e-4), None, train_one, score=score)
        assert measured == [1, 2, 3] and again["kept_segment"] == kept


def test_the_worse_goal_set_decides_not_the_mean(tmp_path, monkeypatch):
    """A segment whose mean is higher because one goal set rose while the other fell loses to one
    that does better on its worse goal set; equal worse sets fall to the mean, then to the later one."""
    from training.pipeline import segments as seg

    cases = {"mean_hides_a_loss": (((0.99, 0.91), (0.95, 0.94)), 2),
             "tie_on_worse_set": (((0.96, 0.93), (0.93, 0.93)), 1),
             "full_tie": (((0.95, 0.93), (0.93, 0.95)), 2)}
    for name, (choices, kept) in cases.items():
        train_one, _ = _fake_segments(monkeypatch, (0.9, 0.9))

        def score(folder, choices=choices):
            region, top = choices[int(folder.name.removeprefix("segment")) - 1]
            return {"region": region, "top": top, "mean": (region + top) / 2}

        metrics = seg.run_segments(tmp_path / name, PPOConfig(), (1e-3, 3e-4), None, train_one, score=score)
        assert metrics["kept_segment"] == kept, name


def test_a_chain_from_before_the_choice_is_measured_when_resumed(tmp_path, monkeypatch):
    """Segments that finished before the choice existed (no ``choice`` in segment.json) are measured
    when the stage is run again, and nothing is trained again."""
    from training.pipeline import segments as seg

    train_one, starts = _fake_segments(monkeypatch, (0.9, 0.9))
    stage_dir = tmp_path / "naive"
    seg.run_segments(stage_dir, PPOConfig(), (1e-3, 3e-4), None, train_one,
                     score=lambda folder: {"region": 0.5, "top": 0.5, "mean": 0.5})
    for i in (1, 2):
        marker = stage_dir / f"segment{i}" / "segment.json"
        marker.write_text(json.dumps({k: v for k, v in json.loads(marker.read_text()).items() if k != "choice"}))
    metrics = seg.run_segments(stage_dir, PPOConfig(), (1e-3, 3e-4), None, train_one,
                               score=lambda folder: {"region": 1.0, "top": 0.9, "mean": 0.95 - 0.1 * (folder.name == "segment2")})
    assert len(starts) == 2 and metrics["kept_segment"] == 1
    assert json.loads((stage_dir / "segment2" / "segment.json").read_text())["choice"]["mean"] == pytest.approx(0.85)


def test_segment_validation_and_choice_without_their_files(tmp_path):
    from training.pipeline.segments import choice_success, validated

    (tmp_path / "metrics.json").write_text(json.dumps({"frames": 10}))
    assert validated(tmp_path) is None  # trained without checkpoint selection: reported as such
    with pytest.raises(ValueError, match="saved no checkpoint.pt"):
        choice_success(tmp_path, 6)
