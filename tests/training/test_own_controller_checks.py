"""A controller of your own by ``module:attribute`` or entry point: loaded like a bundled name and
checked first (shapes, dtype, range, team sizes, determinism under a seed), each wrong answer
with a message that says what was wrong; and the short, safe names conditions store."""

from __future__ import annotations

import json

import pytest

from sim.rollout import rollout
from sim.scenario import LeaderFollowerConfig
from training import controller_refs as refs
from training.controllers import available_controllers, load_controller

HERE = "tests.training.own_controllers"


@pytest.mark.parametrize("attribute", ["Good", "make_good", "good_instance"])
def test_a_class_a_factory_or_an_object(attribute: str) -> None:
    controller = load_controller(f"{HERE}:{attribute}")
    episodes = rollout(controller, LeaderFollowerConfig(n_agents=4), 2, seed=1)
    assert episodes.positions.shape[-2:] == (4, 2)


@pytest.mark.parametrize(("attribute", "message"), [
    ("WrongShape", r"returned shape \(4,\) for observations \(4, 3, 6\); it must return \(batch, "
                   r"n_agents\) = \(4, 3\)"),
    ("FloatActions", r"returned dtype torch.float32; actions are integers 0..4"),
    ("OutOfRange", r"returned actions from 7 to 7; they must be in 0..4"),
    ("FixedSize", r"returned shape \(4, 6\) for observations \(4, 3, 6\)"),
    ("GlobalRandom", r"is not deterministic under a seed: two rollouts with seed \d+ differ; draw "
                     r"random numbers only from the generator"),
    ("Raises", r"act\(obs, generator\) raised RuntimeError: no policy loaded"),
    ("NeedsArguments", r"is a class or function that needs arguments"),
    ("NOT_A_CONTROLLER", r"is a int, not a controller: it needs an act\(obs, generator\) method"),
    ("Missing", r"tests.training.own_controllers has no attribute 'Missing'"),
])
def test_wrong_controllers_are_refused_with_the_reason(attribute: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        load_controller(f"{HERE}:{attribute}")


def test_a_module_that_is_not_there() -> None:
    with pytest.raises(ValueError, match="importing 'no_such_team.policy' failed"):
        load_controller("no_such_team.policy:controller")
    with pytest.raises(ValueError, match="no module named 'no_such_team.policy' can be imported"):
        refs.check_reference("no_such_team.policy:controller")
    with pytest.raises(ValueError, match="is not a module:attribute reference"):
        refs.check_reference("my team:x")


def test_stored_names_are_short_and_safe(tmp_path) -> None:
    long_path = str(tmp_path / ("a" * 80) / "ours" / "checkpoint.pt")
    for reference in (long_path, f"{HERE}:Good", "x" * 40, "runs/seed1/naive.pt"):
        name = refs.stored_name(reference)
        assert refs.check_name(name) == name and len(name) <= refs.MAX_NAME
        assert "/" not in name and ":" not in name
        assert refs.stored_name(reference) == name  # the same reference, the same name
    assert refs.stored_name(long_path).startswith("ours-")
    assert refs.stored_name(f"{HERE}:Good").startswith("good-")
    assert refs.stored_name("scripted_pd") == "scripted_pd"
    for bad in ("ours/high", "my.team", "a" * 25, "", "-x"):
        with pytest.raises(ValueError, match="cannot name a condition"):
            refs.check_name(bad)


def test_an_alias_loads_its_reference_and_is_offered(monkeypatch) -> None:
    monkeypatch.setenv(refs.ALIASES_ENV, "{}")  # restored after the test
    refs.register_alias("my-team", f"{HERE}:Good")
    assert "my-team" in available_controllers()
    assert load_controller("my-team").name == "good"
    with pytest.raises(ValueError, match="already given to"):
        refs.register_alias("my-team", f"{HERE}:make_good")
    monkeypatch.setenv(refs.ALIASES_ENV, json.dumps({"ours": f"{HERE}:Good"}))
    with pytest.raises(ValueError, match="'ours' is bundled with leaderid"):
        load_controller("ours")


def test_an_entry_point_name(tmp_path, monkeypatch) -> None:
    """An installed package's ``leaderid.controllers`` entry point (its metadata on sys.path)."""
    info = tmp_path / "my_team-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: my-team\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[leaderid.controllers]\nmy-good-team = {HERE}:Good\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert "my-good-team" in available_controllers()
    assert load_controller("my-good-team").name == "good"
    refs.check_reference("my-good-team")
