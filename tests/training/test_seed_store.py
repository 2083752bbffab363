"""The seed store (``training/bundled/seeds.json``) and the tables over seeds: means, 95 % t-intervals,
each seed's figure beside them, and the targets judged per seed and on the means."""

import copy
import json
import math

import pytest
from scipy import stats

from training.pipeline.bundle import BUNDLED, bundle_seed, bundled_metrics, render_readme
from training.report import seed_tables
from training.report.readme_blocks import readme_blocks
from training.report.seeds import load_seeds, observer_files, seed_entry, store_entries


def _entries(successes: dict[int, float | None]) -> list[dict]:
    """Fake seeds made from the bundled evaluation, Naive MARL's success in the paper's region set per seed."""
    metrics = bundled_metrics()
    out = []
    for seed, success in successes.items():
        info = copy.deepcopy(metrics)
        info["seed"] = seed
        if success is None:
            del info["evaluation"]["naive"]["region"]["task"]["success_rate"]
        else:
            info["evaluation"]["naive"]["region"]["task"]["success_rate"] = success
        info["evaluation"]["ours"]["top"]["frozen_adversary_accuracy"] = 0.1 + 0.2 * seed
        out.append(seed_entry(info))
    return out


def _row(lines: list[str], *first: str) -> list[str]:
    start = "| " + " | ".join(first) + " |"
    return [c.strip() for c in next(line for line in lines if line.startswith(start)).split("|")[1:-1]]


def test_three_seeds_give_the_mean_the_t_interval_and_each_seed():
    entries = _entries({0: 0.90, 1: 0.95, 2: 0.97})
    values = [0.90, 0.95, 0.97]
    mean = sum(values) / 3
    sd = math.sqrt(sum((v - mean) ** 2 for v in values) / 2)
    half = stats.t.ppf(0.975, 2) * sd / math.sqrt(3)
    expected = f"{mean:.3f} ± {half:.3f} (0.900 / 0.950 / 0.970)"
    assert _row(seed_tables.headline_table(entries), "Naive MARL", "paper's region")[2] == expected
    assert _row(seed_tables.comparison_table(entries), "Naive MARL", "paper's region")[2] == expected
    # A figure every seed shares: interval 0, each seed's figure beside it.
    shared = entries[0]["results"]["naive"]["top"]["n6"]["success"]
    assert _row(seed_tables.headline_table(entries), "Naive MARL", "goal at top")[2] == \
        f"{shared:.3f} ± 0.000 ({shared:.3f} / {shared:.3f} / {shared:.3f})"
    caption = seed_tables.seeds_caption(entries)
    assert "Seeds 0, 1, 2 (n = 3 seeds)" in caption and "(0 / 1 / 2)" in caption
    # Step 20 of the fresh observers is a column of its own.
    header = seed_tables.observers_table(entries)[0]
    assert "fresh SetObserver step 20" in header and "fresh Scalable-LSTM final step" in header


def test_one_seed_is_its_figure_without_an_interval():
    entries = _entries({0: 0.974})
    assert _row(seed_tables.headline_table(entries), "Naive MARL", "paper's region")[2] == "0.974"
    assert "n = 1 seed" in seed_tables.seeds_caption(entries)
    assert not any("±" in line for line in seed_tables.comparison_table(entries))


def test_a_seed_without_a_figure_is_named_and_left_out_of_the_mean():
    entries = _entries({0: 0.90, 1: None, 2: 0.96})
    mean, _, half = 0.93, None, stats.t.ppf(0.975, 1) * math.sqrt(((0.03) ** 2 * 2) / 1) / math.sqrt(2)
    assert _row(seed_tables.headline_table(entries), "Naive MARL", "paper's region")[2] == \
        f"{mean:.3f} ± {half:.3f} (0.900 / — / 0.960)"


def test_targets_are_judged_per_seed_and_on_the_means():
    entries = _entries({0: 0.96, 1: 0.90, 2: 0.97})  # seed 1 misses Naive MARL's 0.95 in the region
    lines = seed_tables.targets_table(entries)
    row = _row(lines, "Naive MARL success n = 6 ≥ 0.95", "paper's region")
    assert row[3] == "**missed**"  # mean 0.943
    assert row[4] == "does not clear it"
    assert row[5:] == ["0.960 met", "0.900 **missed**", "0.970 met"]
    # Ours' frozen adversary with the goal at the top: 0.1, 0.3, 0.5 against at most 0.35.
    row = _row(lines, "Ours frozen adversary ≤ 0.35", "goal at top")
    assert row[5:] == ["0.100 met", "0.300 met", "0.500 **missed**"] and row[3] == "met"
    assert "- Seeds that meet every target: 0 (seeds judged: 0, 1, 2)." in lines
    assert any(line.startswith("- Seed 1: 15 of 16 targets met; missed: Naive MARL success n = 6 (paper's region) 0.900")
               for line in lines)
    assert "- On the means (n = 3 seeds): 15 of 16 targets met; missed: Naive MARL success n = 6 (paper's region) " \
           "0.943." in lines
    position = seed_tables.seed_position(entries, 0)[0]
    assert position.startswith("- Seed 0 (the bundled teams) against seeds 1, 2, on the headline table's 50 figures")


def test_table_one_over_seeds():
    entries = _entries({0: 0.9, 1: 0.9})
    entries[1]["table1"] = [{**r, "accuracy": r["accuracy"] - 0.1} for r in entries[1]["table1"]]
    row = _row(seed_tables.table_one_over_seeds(entries), "LSTM", "paper")
    first = entries[0]["table1"][1]["accuracy"]
    assert row[2].endswith(f"({first:.3f} / {first - 0.1:.3f})") and row[2].startswith(f"{first - 0.05:.3f} ± ")
    assert row[5] == "no"


def _fake_run(path, metrics, seed, budget=None, observer=True):
    """A finished `train all` folder as ``load_run`` reads it: the bundled evaluation under another seed
    (and, with ``observer``, the bundled Scalable-LSTM as its stage-2 adversary)."""
    (path / "evaluation").mkdir(parents=True)
    if observer:
        (path / "adversary").mkdir()
        (path / "adversary" / "checkpoint.pt").write_bytes((BUNDLED / "scalable_lstm.pt").read_bytes())
        (path / "adversary" / "stage.json").write_text(json.dumps({
            "result": {}, "seconds": 1.0, "finished_at": 1.0,
            "provenance": {"command": f"leaderid train all --seed {seed} --out {path}", "commit": "e" * 40}}))
    (path / "pipeline.json").write_text(json.dumps({"budget_name": metrics["budget_name"], "seed": seed,
                                                    "budget": budget or metrics["budget"], "started_at": 0.0}))
    evaluation = copy.deepcopy(metrics["evaluation"])
    evaluation["ours"]["region"]["task"]["success_rate"] = 0.5
    command = f"leaderid train all --budget {metrics['budget_name']} --seed {seed} --threads 1 --out {path}"
    (path / "evaluation" / "stage.json").write_text(json.dumps({
        "result": evaluation, "seconds": 1.0, "finished_at": 1.0,
        "provenance": {"command": command, "commit": "f" * 40, "cpu": {"model": "Test", "torch_capability": "AVX2"}}}))
    return path


def test_seed_only_adds_a_seed_and_leaves_the_bundled_files(tmp_path):
    dest = tmp_path / "bundled"
    dest.mkdir()
    metrics = bundled_metrics()
    (dest / "metrics.json").write_text(json.dumps(metrics))
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- generated: headline (leaderid bundle; do not edit) -->\nold\n"
                      "<!-- end generated: headline -->\n")
    store = bundle_seed(_fake_run(tmp_path / "seed1", metrics, 1), dest, (readme,))
    assert list(store["seeds"]) == ["0", "1"]  # the bundled seed's entry is written beside it
    assert store["seeds"]["1"]["command"].startswith("leaderid train all --budget bundled --seed 1")
    assert store["seeds"]["1"]["commit"] == "f" * 40 and store["seeds"]["1"]["added_by"]["commit"]
    assert json.loads((dest / "metrics.json").read_text()) == metrics  # the bundled seed stays as it was
    own = metrics["evaluation"]["ours"]["region"]["task"]["success_rate"]
    text = readme.read_text()
    assert f"({own:.3f} / 0.500)" in text and "Seeds 0, 1 (n = 2 seeds)" in text
    # The same seed again replaces its entry; the bundled seed and another budget are refused.
    store = bundle_seed(_fake_run(tmp_path / "again", metrics, 1), dest, (readme,))
    assert list(store["seeds"]) == ["0", "1"] and store["seeds"]["1"]["run"] == str(tmp_path / "again")
    with pytest.raises(ValueError, match="the bundled seed"):
        bundle_seed(_fake_run(tmp_path / "zero", metrics, 0), dest, (readme,))
    with pytest.raises(ValueError, match="differs in frames"):
        bundle_seed(_fake_run(tmp_path / "other", metrics, 2, {**metrics["budget"], "frames": 1}), dest, (readme,))
    assert list(load_seeds(dest / "seeds.json")["seeds"]) == ["0", "1"]


def test_seed_only_keeps_the_seeds_observer_beside_the_store(tmp_path):
    dest = tmp_path / "bundled"
    dest.mkdir()
    metrics = bundled_metrics()
    (dest / "metrics.json").write_text(json.dumps(metrics))
    (dest / "scalable_lstm.pt").write_bytes((BUNDLED / "scalable_lstm.pt").read_bytes())
    with pytest.raises(ValueError, match="no stage-2 adversary"):
        bundle_seed(_fake_run(tmp_path / "bare", metrics, 2, observer=False), dest, ())
    run = _fake_run(tmp_path / "seed1", metrics, 1)
    kept = bundle_seed(run, dest, ())["seeds"]["1"]["observer"]
    assert kept["file"] == "seed_observers/scalable_lstm.seed1.pt"
    assert (dest / kept["file"]).read_bytes() == (run / "adversary" / "checkpoint.pt").read_bytes()
    assert kept["command"] == f"leaderid train all --seed 1 --out {run}" and kept["commit"] == "e" * 40
    assert "observer" not in load_seeds(dest / "seeds.json")["seeds"]["0"]  # the bundled seed's is scalable_lstm.pt
    assert observer_files(dest / "seeds.json") == {0: dest / "scalable_lstm.pt", 1: dest / kept["file"]}
    (dest / kept["file"]).write_bytes(b"another model")
    with pytest.raises(ValueError, match="sha256 differs.*--seed-only"):
        observer_files(dest / "seeds.json")
    (dest / kept["file"]).unlink()
    with pytest.raises(ValueError, match="missing"):
        observer_files(dest / "seeds.json")


def test_the_committed_store_holds_the_bundled_seed_as_metrics_json_has_it():
    metrics = bundled_metrics()
    store = load_seeds(BUNDLED / "seeds.json")
    entries = {e["seed"]: e for e in store_entries(store)}
    assert entries[metrics["seed"]] == seed_entry(metrics, metrics["made_by"])
    assert store["budget"] == metrics["budget"]
    for entry in entries.values():
        assert entry["command"].startswith("leaderid train all --budget ") and len(entry["commit"]) == 40
        for by_gs in entry["results"].values():
            for gs in ("region", "top"):
                assert {"n6", "n12"} <= set(by_gs[gs])
        assert {r["model"] for r in entry["table1"]} == {"random", "lstm", "cnn", "scalable_lstm"}
    blocks = readme_blocks(metrics, store)
    assert render_readme("<!-- generated: targets (leaderid bundle; do not edit) -->\n.\n"
                         "<!-- end generated: targets -->", metrics, store).count("target") >= 1
    assert blocks["seeds"].count("| `leaderid train all") == len(entries)
