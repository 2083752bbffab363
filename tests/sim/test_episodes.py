"""Episode files round-trip; damaged files raise EpisodeFormatError."""

import numpy as np
import pytest

from sim import (
    EpisodeFormatError,
    LeaderFollowerConfig,
    RandomController,
    load_episodes,
    rollout,
    save_episodes,
)


@pytest.fixture
def episodes():
    return rollout(RandomController(), LeaderFollowerConfig(n_agents=4), 6, seed=1)


def test_round_trip(tmp_path, episodes):
    path = save_episodes(episodes, tmp_path / "e.npz")
    back = load_episodes(path)
    for field in ("positions", "velocities", "actions", "goal", "leader", "labels"):
        np.testing.assert_array_equal(getattr(back, field), getattr(episodes, field))
    assert back.controller == "random" and back.seed == 1 and back.n_agents == 4
    assert back.positions.shape == (6, 51, 4, 2)
    assert LeaderFollowerConfig.from_json(back.config_json) == LeaderFollowerConfig(n_agents=4)


def test_truncated_file(tmp_path, episodes):
    path = save_episodes(episodes, tmp_path / "e.npz")
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(EpisodeFormatError, match="truncated or corrupt"):
        load_episodes(path)


def test_wrong_files(tmp_path):
    with pytest.raises(EpisodeFormatError, match="no such"):
        load_episodes(tmp_path / "missing.npz")
    other = tmp_path / "other.npz"
    np.savez(other, x=np.zeros(3))
    with pytest.raises(EpisodeFormatError, match="meta"):
        load_episodes(other)
    text = tmp_path / "text.npz"
    text.write_text("hello")
    with pytest.raises(EpisodeFormatError):
        load_episodes(text)


def test_future_schema_version_refused(tmp_path, episodes):
    import json

    path = save_episodes(episodes, tmp_path / "e.npz")
    with np.load(path) as d:
        arrays = {k: d[k] for k in d.files}
    meta = json.loads(str(arrays["meta"]))
    meta["schema_version"] = 99
    arrays["meta"] = np.array(json.dumps(meta))
    np.savez(path, **arrays)
    with pytest.raises(EpisodeFormatError, match="schema version 99"):
        load_episodes(path)
