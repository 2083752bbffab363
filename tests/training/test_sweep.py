"""`leaderid sweep`: sweep files are checked, a two-point smoke sweep runs on local Ray, resumes
without rerunning a finished point, and its folder feeds the report's frontier."""

import json

import pytest

from training.pipeline.sweep import (
    finished_result,
    load_sweep,
    run_sweep,
    select_points,
    sweep_results,
)

SMOKE = """
name = "smoke"
budget = "smoke"
seeds = [0]

[[points]]
method = "naive"

[[points]]
method = "robust"
hiding_weight = 2.0
observers = ["scalable_lstm"]
warmup_steps = 1
reset_every = 1

[observe]
train_episodes = 40
test_episodes = 20
episodes = 30
max_epochs = 2
goal_sets = ["top"]
observers = ["scalable_lstm"]
"""


def test_sweep_file_grid_and_errors(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('budget = "smoke"\nseeds = [0, 1]\n[[points]]\nmethod = "robust"\nhiding_weight = [0.5, 2.0]\n'
                    'reward = ["prob", "indicator"]\n')
    spec = load_sweep(path)
    assert len(spec.points) == 2 * 2 * 2 and len({p.label for p in spec.points}) == 8
    assert spec.points[0].label == "robust_hiding_weight=0.5_reward=prob__seed0"
    bad = {
        'budget = "huge"\n[[points]]\nmethod = "naive"\n': "budget must be one of",
        'budget = "bundled"\n[[points]]\nmethod = "naive"\n': "a sweep trains from scratch: use one of smoke, default, paper",
        '[[points]]\nmethod = "magic"\n': "method must be one of",
        '[[points]]\nmethod = "robust"\nhiding_wieght = 1.0\n': "unknown robust setting",
        '[[points]]\nmethod = "naive"\nhiding_weight = 1.0\n': "takes no settings",
        'seeds = []\n[[points]]\nmethod = "naive"\n': "seeds must be",
        'seed = [0]\n[[points]]\nmethod = "naive"\n': "unknown key",
        '[[points]]\nmethod = "naive"\n[observe]\ntrain = 3\n': "unknown \\[observe\\] key",
        'name = "x"\n': "at least one \\[\\[points\\]\\]",
        '[[points]\n': "not valid TOML",
    }
    for text, message in bad.items():
        path.write_text(text)
        with pytest.raises(ValueError, match=message):
            load_sweep(path)


@pytest.mark.slow
def test_two_point_smoke_sweep_on_local_ray_resumes(tmp_path):
    ray = pytest.importorskip("ray")
    sweep_file = tmp_path / "smoke.toml"
    sweep_file.write_text(SMOKE)
    out, store = tmp_path / "sweep", tmp_path / "store"
    try:  # a run limited to one point takes the first in the file's order and leaves the other unfinished
        run_sweep(sweep_file, out, num_cpus=2, threads=1, store=store, max_points=1)
    finally:
        ray.shutdown()
    assert [r["method"] for r in sweep_results(out)] == ["naive"] and len(list(store.glob("points/*/result.json"))) == 1
    try:
        run_sweep(sweep_file, out, num_cpus=2, threads=1, store=store)
    finally:
        ray.shutdown()
    results = {r["method"]: r for r in sweep_results(out)}
    assert set(results) == {"naive", "robust"}
    for r in results.values():
        top = r["goal_sets"]["top"]
        assert top["task"]["episodes"] == 30
        obs = top["observe"]["observers"]["scalable_lstm"]
        assert 0.0 <= obs["accuracy"] <= 1.0 and obs["epochs_run"] <= 2
        assert top["observe"]["train_episodes"] == 40 and top["observe"]["test_episodes"] == 20
    # What the robust team's own observers scored at the end of training (its scalars.csv); naive has none.
    assert set(results["robust"]["training_observers"]) == {"scalable_lstm"}
    assert 0.0 <= results["robust"]["training_observers"]["scalable_lstm"] <= 1.0
    assert results["naive"]["training_observers"] is None
    # The stage's own test, n = 12 zero-shot included, is kept with the point.
    for method, r in results.items():
        stage = json.loads((out / "points" / r["label"] / method / "stage.json").read_text())
        assert r["stage_eval"] == stage["result"]["metrics"]["eval"] and "n12_top" in r["stage_eval"], method
    # Each point is an ordinary run folder: its stage, with provenance, and the shared stage linked in.
    robust = out / "points" / results["robust"]["label"]
    assert json.loads((robust / "robust" / "stage.json").read_text())["provenance"]["commit"]
    naive = out / "points" / results["naive"]["label"]
    assert (naive / "naive").is_symlink() and (naive / "naive" / "checkpoint.pt").is_file()
    assert json.loads((robust / "point.json").read_text())["settings"]["hiding_weight"] == 2.0
    # Resuming: every point is done, so nothing runs (Ray is not even started) and nothing changes.
    stamp = {p: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")}
    run_sweep(sweep_file, out)
    assert not ray.is_initialized()
    assert {p: p.stat().st_mtime_ns for p in out.glob("points/*/result.json")} == stamp
    # A lost result is measured again from the finished stage, without retraining it.
    ckpt = (robust / "robust" / "checkpoint.pt").stat().st_mtime_ns
    (robust / "result.json").unlink()
    try:
        run_sweep(sweep_file, out, num_cpus=1)
    finally:
        ray.shutdown()
    assert (robust / "result.json").is_file() and (robust / "robust" / "checkpoint.pt").stat().st_mtime_ns == ckpt
    # The store kept both points, results only; a new run folder (another session, another machine)
    # takes them from it and runs nothing, and what the robust team's observers scored comes along.
    assert sorted(p.parent.name for p in store.glob("points/*/result.json")) == sorted(r["label"] for r in results.values())
    assert (store / "sweep.toml").read_text() == SMOKE and not list(store.glob("points/*/robust"))
    other = tmp_path / "other"
    run_sweep(sweep_file, other, store=store)
    assert not ray.is_initialized()
    again = {r["method"]: r for r in sweep_results(other)}
    assert {m: r["goal_sets"] for m, r in again.items()} == {m: r["goal_sets"] for m, r in results.items()}
    assert again["robust"]["training_observers"] == results["robust"]["training_observers"]
    assert {r["label"] for r in sweep_results(store)} == {r["label"] for r in results.values()}
    stored = json.loads((store / "points" / results["robust"]["label"] / "result.json").read_text())
    assert stored["budget"] == "smoke" and stored["trained_by"]["commit"] and stored["measured_by"]["command"]


def test_a_run_can_take_only_some_unfinished_points(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('budget = "smoke"\nseeds = [0, 1, 2]\n[[points]]\nmethod = "naive"\n[[points]]\nmethod = "robust"\n'
                    'hiding_weight = [3.0, 10.0]\n')
    points = load_sweep(path).points
    labels = lambda ps: [p.label for p in ps]  # noqa: E731
    assert labels(select_points(points)) == labels(points)
    assert labels(select_points(points, ["robust_*__seed2"])) == ["robust_hiding_weight=3__seed2", "robust_hiding_weight=10__seed2"]
    assert labels(select_points(points, ["naive__seed0", "*=10__seed1"])) == ["naive__seed0", "robust_hiding_weight=10__seed1"]
    assert labels(select_points(points, max_points=2)) == labels(points)[:2]
    assert labels(select_points(points, ["robust_*"], max_points=1)) == ["robust_hiding_weight=3__seed0"]
    with pytest.raises(ValueError, match="matches no point of the sweep; its labels are e.g. naive__seed0"):
        select_points(points, ["robust_hiding_weight=30*"])
    with pytest.raises(ValueError, match="at least 1"):
        select_points(points, max_points=0)
    # A pattern that matches nothing, or no points at all, fails before the sweep writes anything.
    with pytest.raises(ValueError, match="matches no point"):
        run_sweep(path, tmp_path / "out", only=["nothing"])
    with pytest.raises(ValueError, match="at least 1"):
        run_sweep(path, tmp_path / "out", max_points=0)
    assert not (tmp_path / "out").exists()


def test_points_start_in_the_sweep_files_order_with_their_shared_stages_just_before():
    """The scheduler keeps the file's order itself (Ray queues a task whose arguments became ready
    late behind tasks that were ready at once): the next task is the first point that can start; a
    point that needs its seed's shared stages brings them in first; points waiting for shared stages
    in flight let later points go."""
    from training.pipeline.sweep import Point, next_task

    def needs(p):
        return () if p.method == "robust" else ("naive",)

    queue = [Point("robust", {}, 0), Point("naive", {}, 0), Point("naive", {}, 1), Point("ours", {}, 0),
             Point("robust", {"hiding_weight": 3.0}, 0)]
    shared: dict[int, str] = {}
    assert next_task(queue, shared, needs) == ("point", queue[0])
    queue.pop(0)
    assert next_task(queue, shared, needs) == ("shared", 0)
    shared[0] = "running"
    assert next_task(queue, shared, needs) == ("shared", 1)  # naive seed 1 waits for its own
    shared[1] = "running"
    assert next_task(queue, shared, needs) == ("point", queue[-1])  # the robust point does not wait
    shared[1] = "done"
    assert next_task(queue, shared, needs) == ("point", queue[1])
    shared[0] = "done"
    assert next_task(queue, shared, needs) == ("point", queue[0])
    assert next_task([Point("naive", {}, 0)], {0: "running"}, needs) is None


def test_a_result_counts_only_for_the_budget_and_test_it_was_measured_with_and_its_n12(tmp_path):
    observe = {"train_episodes": 40, "goal_sets": ["top"]}
    path = tmp_path / "result.json"
    assert finished_result(path, "smoke", observe) is None
    path.write_text(json.dumps({"label": "x", "budget": "smoke", "observe": observe}))
    assert finished_result(path, "smoke", observe) is None  # no zero-shot n = 12: not finished
    stage_eval = {"n12_top": {"success_rate": 0.5}}
    path.write_text(json.dumps({"label": "x", "budget": "smoke", "observe": observe, "stage_eval": stage_eval}))
    assert finished_result(path, "smoke", dict(observe))["label"] == "x"
    assert finished_result(path, "default", observe) is None
    assert finished_result(path, "smoke", {**observe, "train_episodes": 1000}) is None
    path.write_text(json.dumps({"label": "x"}))  # written before results carried their test
    assert finished_result(path, "smoke", observe) is None


def test_frontier_table_and_figure_from_results(tmp_path):
    from training.report.frontier import frontier_figure, frontier_table

    def point(method, weight, seed, success, acc):
        obs = {"scalable_lstm": {"accuracy": acc, "accuracy_step20": acc / 2},
               "set_observer": {"accuracy": acc + 0.05, "accuracy_step20": acc / 2}}
        return {"method": method, "settings": {"hiding_weight": weight}, "seed": seed, "label": f"{method}{weight}{seed}",
                "train_seconds": 1.0, "goal_sets": {"top": {"task": {"success_rate": success}, "observe": {"observers": obs}}}}

    results = [point("robust", 1.0, s, 0.9, 0.6 + 0.01 * s) for s in range(3)] + [point("robust", 4.0, 0, 0.5, 0.3)]
    # Zero-shot n = 12 from the training stage's own test, where a point kept it (here two seeds of three).
    for s, rate in ((0, 0.7), (1, 0.8)):
        results[s]["stage_eval"] = {"n12_top": {"success_rate": rate}, "n12_region": {"success_rate": 0.1}}
    lines = frontier_table(results, [])
    rows = [line for line in lines[2:]]
    assert len(rows) == 2
    # Each cell: the mean ± its 95 % t-interval, then each seed's own figure ("—" where a seed has none).
    assert ("| Robust | hiding_weight=1.0 | goal at top | 0, 1, 2 | 0.900 ± 0.000 (0.900 / 0.900 / 0.900) | "
            "0.750 ± 0.635 (0.700 / 0.800 / —) (2 of 3 seeds) | 0.610 ± 0.025 (0.600 / 0.610 / 0.620) |") in rows[0]
    assert "| 0.500 | — | 0.300 |" in rows[1]
    assert "| 0.660 ± " in rows[0]  # best observer: the SetObserver, 0.05 above
    assert rows[0].endswith("| — |")  # no training observers recorded for these points
    frontier_figure(results, [], tmp_path / "f.png")
    assert (tmp_path / "f.png").stat().st_size > 10_000


def test_frontier_findings_judge_the_targets_on_seed_means_and_each_seed():
    from training.report.frontier import frontier_findings

    def point(method, settings, seed, success, acc, own=None, n12=0.9):
        obs = {"scalable_lstm": {"accuracy": acc - 0.1}, "set_observer": {"accuracy": acc}}
        return {"method": method, "settings": settings, "seed": seed, "training_observers": own and {"set_observer": own},
                "stage_eval": {f"n12_{gs}": {"success_rate": n12} for gs in ("region", "top")},
                "goal_sets": {gs: {"task": {"success_rate": success[i]}, "observe": {"observers": obs}}
                              for i, gs in enumerate(("region", "top"))}}

    results = [point("robust", {"hiding_weight": 3.0}, s, (0.95, 0.92), 0.45 + 0.01 * s, own=0.3) for s in range(3)]
    results += [point("robust", {"hiding_weight": 30.0}, 0, (0.6, 0.95), 0.2)]  # hides, fails the task
    results += [point("naive", {}, 0, (0.96, 0.97), 0.99), point("naive", {}, 1, (0.96, 0.94), 0.99),
                point("naive", {}, 2, (0.97, 0.99), 0.99, n12=0.7)]
    text = "\n".join(frontier_findings(results))
    assert "met by Robust (hiding_weight=3.0)." in text  # mean best observer 0.46, success 0.95 / 0.92
    assert "least often: Robust (hiding_weight=3.0), 0.460 / 0.460 (success 0.950 / 0.920; 3 seeds)" in text
    assert "Robust (hiding_weight=3.0): the SetObserver it trained against found its leader 0.300" in text
    assert "Naive MARL 2 of 3 (seeds 0, 2), 1 with n = 12 as well (seed 0)" in text
    assert "overlaps" not in text  # Naive MARL's 0.99 lies far outside the best setting's interval
    # A setting whose seeds' interval overlaps the best one's on each goal set is named beside it.
    close = results + [point("robust", {"hiding_weight": 10.0}, s, (0.95, 0.95), 0.47 + 0.01 * s) for s in range(3)]
    assert ("least often: Robust (hiding_weight=3.0), 0.460 / 0.460 (success 0.950 / 0.920; 3 seeds).\n  Its seeds' "
            "95 % interval of that figure overlaps, on each goal set, that of: Robust (hiding_weight=10.0).") in \
        "\n".join(frontier_findings(close))
    # A setting with fewer seeds than the rest is not ranked, however low its one seed's figure.
    partial = results + [point("robust", {"hiding_weight": 1.0}, 0, (0.95, 0.95), 0.3)]
    text = "\n".join(frontier_findings(partial))
    assert "least often: Robust (hiding_weight=3.0), 0.460 / 0.460" in text
    assert "Not ranked until they have 3 seeds: Robust (hiding_weight=1.0) 0.300 / 0.300 (1 seed)." in text
    results[0]["goal_sets"]["top"]["observe"]["observers"]["set_observer"]["accuracy"] = 0.7  # mean now above 0.5
    assert "met by no setting" in "\n".join(frontier_findings(results))
    assert frontier_findings([{**results[0], "goal_sets": {"top": results[0]["goal_sets"]["top"]}}]) == []  # one goal set


def test_the_committed_frontier_sweep_is_valid():
    from pathlib import Path

    from training.pipeline.train_all import BUDGETS

    spec = load_sweep(Path(__file__).resolve().parents[2] / "training" / "sweeps" / "frontier.toml")
    assert spec.budget == "default" and {p.method for p in spec.points} == {"robust", "ours", "naive", "cotrained"}
    # The targets: three seeds of every setting, both goal sets, 1000 test episodes.
    seeds: dict[tuple, list[int]] = {}
    for p in spec.points:
        seeds.setdefault((p.method, tuple(sorted(p.settings.items()))), []).append(p.seed)
    assert all(sorted(v) == [0, 1, 2] for v in seeds.values())
    assert set(spec.observe["goal_sets"]) == {"top", "region"} and spec.observe["test_episodes"] == 1000
    # The bundled setting (the default budget's robust stage) is the first point.
    assert spec.points[0].method == "robust" and spec.points[0].settings == BUDGETS["default"].robust


def test_bundle_frontier_from_bundled_metrics(tmp_path):
    """`leaderid bundle --sweep DIR` without a run folder: fixed points from the bundled metrics, the
    sweep's point replaces the bundled run's at the same settings and seed, a second call replaces the
    report's section instead of adding one."""
    from pathlib import Path

    from training.pipeline.bundle import BLOCK, bundle_frontier

    def obs(acc):
        return {"scalable_lstm": {"accuracy": acc, "accuracy_step20": acc / 2},
                "set_observer": {"accuracy": acc, "accuracy_step20": acc / 2}}

    dest = tmp_path / "bundled"
    (dest / "figures" / "report").mkdir(parents=True)
    metrics = json.loads((Path(__file__).resolve().parents[2] / "training" / "bundled" / "metrics.json").read_text())
    metrics.pop("frontier", None)
    assert metrics["budget"]["robust"] == {"hiding_weight": 10.0} and metrics["seed"] == 0
    metrics["evaluation"]["robust"]["top"]["task"]["success_rate"] = 0.11
    (dest / "metrics.json").write_text(json.dumps(metrics))
    (dest / "figures" / "report" / "report.md").write_text("# r\n\n## Comparison\n\nx\n\n"
                                                         "### Success in the paper's region by goal height\n\ny\n")
    readme = tmp_path / "README.md"
    readme.write_text("a\n<!-- generated: frontier (leaderid bundle; do not edit) -->\nold\n"
                      "<!-- end generated: frontier -->\nb\n")
    sweep = tmp_path / "sweep"
    (sweep / "points" / "p").mkdir(parents=True)
    (sweep / "sweep.toml").write_text(SMOKE)
    point = {"method": "robust", "settings": {"hiding_weight": 10.0}, "seed": 0, "label": "p", "train_seconds": 3600.0,
             "goal_sets": {"top": {"task": {"success_rate": 0.9}, "observe": {"observers": obs(0.7)}}}}
    (sweep / "points" / "p" / "result.json").write_text(json.dumps(point))
    for _ in range(2):
        out = bundle_frontier(sweep, dest, (readme,))
    report = (dest / "figures" / "report" / "report.md").read_text()
    assert report.count("## Hiding–task frontier") == 1 and report.index("## Hiding–task frontier") < report.index(
        "### Success in the paper's region")
    assert (dest / "figures" / "report" / "frontier.png").stat().st_size > 10_000
    assert out["frontier"]["made_by"]["command"] and json.loads((dest / "metrics.json").read_text())["frontier"]
    block = BLOCK.search(readme.read_text()).group("body")
    robust = [line for line in block.splitlines() if line.startswith("| Robust")]
    # Goal at top: the sweep's point, not the run's 0.11; the paper's region, which the sweep did
    # not measure: the run's.
    assert len(robust) == 2 and "| goal at top | 0 | 0.900 |" in robust[1]
    region = metrics["evaluation"]["robust"]["region"]["task"]["success_rate"]
    assert f"| paper's region | 0 | {region:.3f} |" in robust[0]
    assert any(line.startswith("| Oracle") for line in block.splitlines())
    with pytest.raises(ValueError, match="not a `leaderid sweep` folder"):
        bundle_frontier(tmp_path / "nowhere", dest, (readme,))


def test_a_chain_from_an_imitation_is_not_merged_into_the_sweeps_point_of_the_same_lambda():
    """The bundled budget's Naive MARL / Ours start from an imitation and train in segments: the sweep's
    from-scratch point of the same method, λ and seed must not stand in for them (nor they for it)."""
    from training.report.frontier import merge_points

    obs = {"scalable_lstm": {"accuracy": 0.9}, "set_observer": {"accuracy": 0.99}}
    row = {"task": {"success_rate": 0.97}, "observe": obs}
    swept = [{"method": m, "settings": s, "seed": 0, "goal_sets": {"top": {"task": {"success_rate": 0.9},
                                                                         "observe": {"observers": obs}}}}
             for m, s in (("naive", {}), ("ours", {"hiding_weight": 10.0}))]
    evaluation = {"naive": {"top": row}, "ours": {"top": row}}
    scratch = {"budget_name": "default", "seed": 0, "evaluation": evaluation, "budget": {"ours_hiding_weight": 10.0}}
    assert merge_points(swept, [scratch]) == swept  # the same settings and seed: the sweep's figures
    chain = {**scratch, "budget_name": "bundled",
             "budget": {"ours_hiding_weight": 10.0, "ours_hiding_target": 0.2, "imitation": {"clone": "followers"},
                        "lrs": [1e-3, 3e-4]}}
    merged = merge_points(swept, [chain])
    assert len(merged) == 4
    added = {p["method"]: p["settings"] for p in merged[2:]}
    assert added == {"naive": {"chain": "bundled"}, "ours": {"hiding_weight": 10.0, "chain": "bundled", "hiding_target": 0.2}}
    assert all(p["goal_sets"]["top"]["task"]["success_rate"] == 0.97 for p in merged[2:])
