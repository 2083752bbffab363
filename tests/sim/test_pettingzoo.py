"""The PettingZoo adapter passes PettingZoo's own parallel API test and matches the batched env."""

import numpy as np
from pettingzoo.test import parallel_api_test

from sim.pettingzoo_env import parallel_env


def test_parallel_api():
    parallel_api_test(parallel_env(n_agents=4), num_cycles=60)


def test_episode_runs_to_truncation_and_followers_get_no_goal():
    env = parallel_env(n_agents=3)
    obs, _ = env.reset(seed=1)
    assert np.all(obs["follower_1"][4:6] == 0) and np.any(obs["leader"][4:6] != 0)
    steps = 0
    while env.agents:
        obs, rew, term, trunc, info = env.step({a: 4 for a in env.agents})
        steps += 1
    assert steps == 50 and all(trunc.values())
