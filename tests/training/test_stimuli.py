"""Stimulus sets: manifest contents, opaque names, determinism, resuming, errors and the CLI."""

from __future__ import annotations

import json
import re
import shutil

import imageio.v3 as iio
import numpy as np
import pytest
import torch

from app.cli import main as cli
from sim.rollout import rollout
from sim.scenario import LeaderFollowerConfig
from training.controllers import available_controllers, load_controller
from training.render.manifest import ManifestError, load_manifest, media_dir
from training.render.stimuli import build_stimulus_set
from training.render.stimulus_task import display_labels
from training.render.video import probe_metadata

ALGORITHMS = ["scripted_pd", "random"]
SMALL = {"demos": 1, "trials": 2, "n_agents": 4, "seed": 7, "size": 64, "seconds": 1.0, "fps": 10,
         "workers": 1, "progress": False}
NAME = re.compile(r"^[0-9a-f]{16}\.(webm|mp4|png)$")


def build(out, **changes):
    return build_stimulus_set(out, ALGORITHMS, **{**SMALL, **changes})


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    out = tmp_path_factory.mktemp("set")
    return build(out)


def files_of(stimulus):
    f = stimulus["files"]
    return [*f["question"].values(), *f["review"].values(), f["poster"]]


def test_manifest_has_the_documented_shape(built):
    m = load_manifest(built, check_files=True)
    assert (m["format"], m["schema_version"]) == ("leaderid-stimuli", 1)
    assert m["created_by"].startswith("leaderid")
    assert (m["seed"], m["n_agents"], m["demos"], m["trials"], m["algorithms"]) == (7, 4, 1, 2, ALGORITHMS)
    assert m["video"] == {"fps": 10, "seconds": 1.0, "size": 64, "formats": ["webm", "mp4"], "clutter": "none"}
    places = [(s["algorithm"], s["role"], s["index"]) for s in m["stimuli"]]
    assert places == [(a, r, i) for a in ALGORITHMS for r, n in (("demo", 1), ("trial", 2)) for i in range(n)]
    for s in m["stimuli"]:
        assert set(s) >= {"id", "algorithm", "role", "index", "leader_label", "labels", "n_agents", "seed", "goal",
                          "success", "files"}
        assert sorted(s["labels"]) == [1, 2, 3, 4] and s["leader_label"] in s["labels"]
        assert s["goal"][1] == pytest.approx(0.9)  # test goals at the top
    assert load_manifest(built.parent) == m  # the folder works as well as the file


@pytest.fixture
def one_thread():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # batch-1 rollouts are much faster on one thread
    yield
    torch.set_num_threads(threads)


def test_manifest_entries_are_the_episodes_they_claim(built, one_thread):
    m = load_manifest(built)
    cfg = LeaderFollowerConfig(n_agents=4, goal_at_top=True)
    for s in m["stimuli"]:
        ep = rollout(load_controller(s["algorithm"]), cfg, 1, s["seed"])
        # The stimulus numbers the rolled-out slots with its own labels; the leader's slot is the
        # episode's.
        assert s["leader_label"] == s["labels"][int(ep.leader[0])]
        assert s["goal"] == pytest.approx(ep.goal[0].tolist(), abs=1e-6)
        assert s["success"] == bool(ep.success()[0])
    by_place = {(s["role"], s["index"]): [] for s in m["stimuli"]}
    for s in m["stimuli"]:
        by_place[(s["role"], s["index"])].append((s["seed"], tuple(s["goal"])))
    for same in by_place.values():  # paired design: every algorithm gets the same test episodes
        assert len(set(same)) == 1


def test_display_numbers_are_drawn_per_condition(built, tmp_path):
    """Issue 19, finding 3: the same trial number had the same leader label in every condition and
    byte-identical posters, so one condition's answer list worked in another."""
    m = load_manifest(built)
    places = {}
    for s in m["stimuli"]:
        places.setdefault((s["role"], s["index"]), {})[s["algorithm"]] = s
    assert len(places) == 3 and all(len(v) == 2 for v in places.values())
    labels = [tuple(v[a]["labels"] for a in ALGORITHMS) for v in places.values()]
    assert all(a != b for a, b in labels)  # each stimulus has its own numbering
    leaders = [tuple(v[a]["leader_label"] for a in ALGORITHMS) for v in places.values()]
    assert any(a != b for a, b in leaders)  # so an answer list does not carry over
    # Posters: at 64 px the discs are too small to carry numbers; at 160 px they do, and the same
    # episode's poster differs between conditions (the numbers do, the positions are paired).
    numbered = load_manifest(build(tmp_path / "numbered", size=160))
    posters = {}
    for s in numbered["stimuli"]:
        posters.setdefault((s["role"], s["index"]), []).append(
            (media_dir(tmp_path / "numbered") / s["files"]["poster"]).read_bytes())
    assert all(len(set(both)) == 2 for both in posters.values())
    # The numbering is a function of (seed, algorithm, role, index) alone, as documented.
    for s in m["stimuli"]:
        drawn = display_labels(7, s["algorithm"], s["role"], s["index"], 4).tolist()
        assert s["labels"] == drawn
    other_seed = [display_labels(8, a, "trial", i, 4).tolist() for a in ALGORITHMS for i in range(2)]
    assert other_seed != [display_labels(7, a, "trial", i, 4).tolist() for a in ALGORITHMS for i in range(2)]


def test_names_ids_and_metadata_never_name_the_algorithm_or_leader(built):
    m = load_manifest(built)
    media = media_dir(built)
    names = [name for s in m["stimuli"] for name in files_of(s)]
    tokens = [name.split(".")[0] for name in names]
    assert all(NAME.match(name) for name in names)
    ids = [s["id"] for s in m["stimuli"]]
    assert len(set(ids)) == len(ids) and all(re.fullmatch(r"[0-9a-f]{16}", i) for i in ids)
    # question, review and poster each have their own token, all distinct and distinct from the ids
    per_stimulus = [{n.split(".")[0] for n in files_of(s)} for s in m["stimuli"]]
    assert all(len(t) == 3 for t in per_stimulus)
    assert len(set(tokens)) == 3 * len(m["stimuli"]) and not set(tokens) & set(ids)
    assert {p.name for p in media.iterdir()} == set(names)
    for s in m["stimuli"]:
        for fmt in ("webm", "mp4"):
            for version in ("question", "review"):
                path = media / s["files"][version][fmt]
                data = path.read_bytes().lower()
                for word in (*ALGORITHMS, "leader"):
                    assert word.encode() not in data
                for key, value in probe_metadata(path):
                    assert key.lower() != "title"
                    assert not any(w in value.lower() for w in (*ALGORITHMS, "leader")), (key, value)


def test_videos_decode_to_the_requested_frames_and_size(built):
    m = load_manifest(built)
    s = m["stimuli"][0]
    for version in ("question", "review"):
        for fmt in ("webm", "mp4"):
            frames = iio.imread(media_dir(built) / s["files"][version][fmt])
            assert frames.shape == (10, 64, 64, 3)
    poster = iio.imread(media_dir(built) / s["files"]["poster"])
    assert poster.shape == (64, 64, 3)


def test_same_seed_same_manifest_and_files(built, tmp_path):
    again = build(tmp_path / "again")
    assert again.read_text() == built.read_text()
    for s in load_manifest(again)["stimuli"]:
        for name in files_of(s):
            assert (media_dir(again) / name).read_bytes() == (media_dir(built) / name).read_bytes()
    other = load_manifest(build(tmp_path / "other", seed=8, trials=1, demos=0))
    old = load_manifest(built)
    assert not {s["id"] for s in other["stimuli"]} & {s["id"] for s in old["stimuli"]}
    assert not {n for s in other["stimuli"] for n in files_of(s)} & {n for s in old["stimuli"] for n in files_of(s)}


def test_resume_keeps_finished_files_and_restores_missing_ones(built, tmp_path):
    out = tmp_path / "resume"
    shutil.copytree(built.parent, out)
    media = out / "media"
    m = load_manifest(out)
    victim = media / m["stimuli"][2]["files"]["review"]["mp4"]
    original = victim.read_bytes()
    victim.unlink()
    (media / ".0123456789abcdef.webm.part").write_bytes(b"half a file")
    (out / "manifest.json").unlink()
    before = {p.name: p.stat().st_mtime_ns for p in media.iterdir() if not p.name.startswith(".")}
    build(out)
    assert (out / "manifest.json").read_text() == built.read_text()
    assert victim.read_bytes() == original
    assert not list(media.glob(".*"))
    for name, mtime in before.items():
        assert (media / name).stat().st_mtime_ns == mtime, f"{name} was rewritten"
    assert "1 files written, 29 kept" in (out / "build.log").read_text().splitlines()[-1]


def test_more_trials_keep_the_existing_stimuli(built, tmp_path):
    out = tmp_path / "more"
    shutil.copytree(built.parent, out)
    bigger = load_manifest(build(out, trials=3))
    old = {(s["algorithm"], s["role"], s["index"]): s for s in load_manifest(built)["stimuli"]}
    for s in bigger["stimuli"]:
        if (s["algorithm"], s["role"], s["index"]) in old:
            assert s == old[(s["algorithm"], s["role"], s["index"])]
    assert "10 files written" in (out / "build.log").read_text().splitlines()[-1]  # 2 new stimuli × 5 files


def test_other_render_settings_make_new_files_not_stale_ones(built, tmp_path):
    out = tmp_path / "resized"
    shutil.copytree(built.parent, out)
    resized = load_manifest(build(out, size=96))
    old = load_manifest(built)
    assert [s["id"] for s in resized["stimuli"]] == [s["id"] for s in old["stimuli"]]
    assert not {n for s in resized["stimuli"] for n in files_of(s)} & {n for s in old["stimuli"] for n in files_of(s)}
    s = resized["stimuli"][0]
    assert iio.imread(media_dir(out) / s["files"]["poster"]).shape == (96, 96, 3)


def test_unavailable_controller_names_the_available_ones(tmp_path):
    with pytest.raises(ValueError, match="available now: .*scripted_pd") as info:
        build_stimulus_set(tmp_path, ["scripted_pd", "no_such_controller"], **SMALL)
    assert "no_such_controller" in str(info.value)
    for name in ("naive", "zheng", "ours"):
        if name not in available_controllers():
            with pytest.raises(ValueError, match=f"not available: {name}"):
                build_stimulus_set(tmp_path, [name], **SMALL)
    assert not (tmp_path / "manifest.json").exists()


@pytest.mark.parametrize("changes, match", [
    ({"demos": -1}, "demos"), ({"demos": 0, "trials": 0}, "at least 1"), ({"n_agents": 1}, "n_agents"),
    ({"size": 63}, "even"), ({"fps": 0}, "fps"), ({"formats": ("webm", "avi")}, "formats"),
    ({"formats": ()}, "formats"), ({"workers": 0}, "workers"), ({"seed": -3}, "seed"),
    ({"clutter": "lots"}, "clutter must be one of none, medium, high, got 'lots'"),
    ({"catch": -1}, "catch must be an integer >= 0"),
])
def test_bad_arguments_are_clear_errors(tmp_path, changes, match):
    with pytest.raises(ValueError, match=match):
        build(tmp_path, **changes)


def test_duplicate_algorithms_are_refused(tmp_path):
    with pytest.raises(ValueError, match="repeated: scripted_pd"):
        build_stimulus_set(tmp_path, "scripted_pd,scripted_pd", **SMALL)


def test_a_second_build_into_the_same_folder_is_refused_while_one_runs(built, tmp_path):
    out = tmp_path / "locked"
    out.mkdir()
    (out / ".build.lock").write_text("1")  # pid 1 is alive
    with pytest.raises(ValueError, match="another build"):
        build(out)
    (out / ".build.lock").write_text("999999999")  # a dead builder's lock is taken over
    build(out, trials=0)


def edit(path, tmp_path, change):
    data = json.loads(path.read_text())
    change(data)
    bad = tmp_path / "manifest.json"
    bad.write_text(json.dumps(data))
    return bad


@pytest.mark.parametrize("change, match", [
    (lambda d: d.update(format="something-else"), "format"),
    (lambda d: d.update(schema_version=2), "schema_version 2"),
    (lambda d: d["stimuli"][0]["files"]["review"].update(mp4="../../etc/passwd"), "files.review.mp4"),
    (lambda d: d["stimuli"][0].update(leader_label=9), "leader_label"),
    (lambda d: d["stimuli"][1].update(id=d["stimuli"][0]["id"]), "twice"),
    (lambda d: d["stimuli"].pop(), "indices"),
    (lambda d: d["stimuli"][0].update(role="practice"), "role"),
    (lambda d: d["video"].update(clutter="lots"), "video.clutter"),
    (lambda d: d["stimuli"][0]["files"]["question"].update(mp4="0123456789abcdef.mp4"), "share one token"),
    (lambda d: d["stimuli"][0]["files"].update(poster=d["stimuli"][0]["files"]["review"]["mp4"][:16] + ".png"),
     "three different tokens"),
])
def test_load_manifest_rejects_bad_manifests(built, tmp_path, change, match):
    with pytest.raises(ManifestError, match=match):
        load_manifest(edit(built, tmp_path, change))


def test_load_manifest_reports_missing_or_corrupt_files(built, tmp_path):
    with pytest.raises(ValueError, match="no stimulus manifest"):
        load_manifest(tmp_path)
    (tmp_path / "manifest.json").write_text('{"format": "leaderid-sti')
    with pytest.raises(ValueError, match="corrupt"):
        load_manifest(tmp_path)
    out = tmp_path / "copy"
    shutil.copytree(built.parent, out)
    next((out / "media").glob("*.webm")).unlink()
    load_manifest(out)  # the manifest itself is fine
    with pytest.raises(ValueError, match="1 of 30 media files missing"):
        load_manifest(out, check_files=True)


@pytest.mark.slow
def test_parallel_build_equals_serial_build(built, tmp_path):
    parallel = build(tmp_path / "parallel", workers=2)
    assert parallel.read_text() == built.read_text()


def test_cli_build_check_and_render(tmp_path, capsys):
    out = tmp_path / "cli"
    args = ["stimuli", "build", "--algorithms", "scripted_pd", "--demos", "1", "--trials", "1", "--n-agents", "3",
            "--size", "64", "--seconds", "1", "--fps", "10", "--workers", "1", "--no-progress", "--out", str(out)]
    assert cli(args) == 0
    printed = capsys.readouterr().out
    assert "seed 0 (the default)" in printed and "4 videos and 2 posters" in printed  # MP4 only by default
    assert cli(["stimuli", "check", str(out)]) == 0
    assert "scripted_pd" in capsys.readouterr().out
    assert cli(args[:-2] + ["--algorithms", "ours,nope", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "available now" in err and "Traceback" not in err

    assert cli(["episodes", "--controller", "scripted_pd", "--episodes", "2", "--n-agents", "3", "--goal-at-top",
                "--out", str(tmp_path / "ep.npz")]) == 0
    assert cli(["render", str(tmp_path / "ep.npz"), "--index", "1", "--out", str(tmp_path / "look"), "--size", "64",
                "--seconds", "1", "--fps", "10"]) == 0
    assert (tmp_path / "look" / "episode1_review.webm").is_file()
    assert cli(["render", str(tmp_path / "ep.npz"), "--index", "2", "--out", str(tmp_path / "look")]) == 2
    assert "index must be in 0..1" in capsys.readouterr().err


def test_clutter_is_recorded_and_gives_new_files_with_the_same_distractors_per_index(built, tmp_path):
    old = load_manifest(built)
    assert old["video"]["clutter"] == "none"
    out = tmp_path / "cluttered"
    shutil.copytree(built.parent, out)
    busy = load_manifest(build(out, clutter="high"), check_files=True)
    assert busy["video"]["clutter"] == "high"
    assert [s["id"] for s in busy["stimuli"]] == [s["id"] for s in old["stimuli"]]
    assert not {n for s in busy["stimuli"] for n in files_of(s)} & {n for s in old["stimuli"] for n in files_of(s)}
    poster = {(s["algorithm"], s["role"], s["index"]): iio.imread(media_dir(out) / s["files"]["poster"]).astype(int)
              for s in busy["stimuli"]}
    plain = {(s["algorithm"], s["role"], s["index"]): iio.imread(media_dir(built) / s["files"]["poster"]).astype(int)
             for s in old["stimuli"]}
    for key in poster:
        assert (poster[key] != plain[key]).any(-1).mean() > 0.01, key
    # Trial 0 of both algorithms starts from the same positions: the same distractors too.
    a, b = poster[("scripted_pd", "trial", 0)], poster[("random", "trial", 0)]
    np.testing.assert_array_equal(a, b)


def test_a_manifest_from_before_clutter_still_loads(built, tmp_path):
    old = edit(built, tmp_path, lambda d: d["video"].pop("clutter"))
    assert "clutter" not in json.loads(old.read_text())["video"]
    assert load_manifest(old)["stimuli"]


def test_catch_stimuli_show_only_the_leader_moving_and_look_like_the_others(built, tmp_path, one_thread):
    from training.render.manifest import CATCH_CONTROLLER

    old = load_manifest(built)
    assert old["catch"] == 0
    out = tmp_path / "with-catch"
    shutil.copytree(built.parent, out)
    m = load_manifest(build(out, catch=2), check_files=True)
    assert m["catch"] == 2
    catch = [s for s in m["stimuli"] if s["role"] == "catch"]
    assert [(s["algorithm"], s["index"]) for s in catch] == [(CATCH_CONTROLLER, 0), (CATCH_CONTROLLER, 1)]
    # Adding catch stimuli leaves every other stimulus (and its files) as it was.
    assert [s for s in m["stimuli"] if s["role"] != "catch"] == old["stimuli"]
    other = next(s for s in m["stimuli"] if s["role"] == "trial")
    for s in catch:
        assert NAME.match(s["files"]["poster"]) and set(s["files"]["question"]) == set(other["files"]["question"])
        q = iio.imread(media_dir(out) / s["files"]["question"]["mp4"])
        assert q.shape == iio.imread(media_dir(out) / other["files"]["question"]["mp4"]).shape
        # The recorded episode: only the leader acts; the followers never do (they move only when
        # the leader pushes past them), so the leader travels much further than any of them.
        ep = rollout(load_controller(CATCH_CONTROLLER), LeaderFollowerConfig(n_agents=4, goal_at_top=True), 1, s["seed"])
        leader = int(ep.leader[0])
        assert (np.delete(ep.actions[0], leader, axis=-1) == 0).all() and (ep.actions[0, :, leader] != 0).any()
        path = np.linalg.norm(np.diff(ep.positions[0], axis=0), axis=-1).sum(axis=0)
        assert path[leader] > 0.5 and np.delete(path, leader).max() < 0.5 * path[leader]
        assert s["leader_label"] in s["labels"]


@pytest.mark.parametrize("change, match", [
    (lambda d: d.update(catch=3), "catch stimuli: indices"),
    (lambda d: d.update(catch=-1), "'catch' must be an integer"),
])
def test_catch_counts_are_checked(built, tmp_path, change, match):
    with pytest.raises(ManifestError, match=match):
        load_manifest(edit(built, tmp_path, change))
