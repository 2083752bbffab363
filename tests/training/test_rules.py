"""The hand-made observers name the agent their cue points at."""

import numpy as np

from training.adversary.rules import most_approached


def test_most_approached_names_the_agent_the_others_close_on():
    rng = np.random.default_rng(0)
    e, t, n = 40, 30, 6
    pos = np.zeros((e, t + 1, n, 2))
    pos[:, 0] = rng.uniform(-1, 1, (e, n, 2))
    target = rng.integers(0, n, e)
    for k in range(t):
        drift = rng.normal(0, 0.02, (e, n, 2))  # everyone wanders, the target too ...
        pull = pos[np.arange(e), k, target][:, None] - pos[:, k]  # ... and the others close on the target
        pos[:, k + 1] = pos[:, k] + drift + 0.05 * pull
    assert (most_approached(pos) == target).mean() > 0.95
    # A team whose members wander alone gives nobody away: about chance.
    pos[:, 1:] = pos[:, :1] + np.cumsum(rng.normal(0, 0.02, (e, t, n, 2)), axis=1)
    assert (most_approached(pos) == target).mean() < 0.5
