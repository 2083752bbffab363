"""Simulator benchmark: batched torch step vs a per-agent Python loop of the same physics.

``leaderid sim bench [--json]`` or ``python -m sim.bench``. Both are timed in the same run.
"""

from __future__ import annotations

import json
import random
import time

import torch

from sim.env import LeaderFollowerEnv
from sim.physics import N_ACTIONS, PhysicsParams
from sim.reference import reference_step
from sim.scenario import LeaderFollowerConfig

CASES = [(6, 1), (6, 64), (6, 1024), (6, 8192), (3, 1024), (12, 1024), (24, 1024)]


def batched_steps_per_s(n: int, batch: int, min_time: float = 0.5) -> float:
    env = LeaderFollowerEnv(LeaderFollowerConfig(n_agents=n, steps=10**9), batch)
    env.reset(0)
    gen = torch.Generator().manual_seed(1)
    actions = [torch.randint(0, N_ACTIONS, (batch, n), generator=gen) for _ in range(16)]
    with torch.inference_mode():
        for a in actions[:4]:
            env.step(a)
        steps, start = 0, time.perf_counter()
        while (elapsed := time.perf_counter() - start) < min_time:
            for a in actions:
                env.step(a)
            steps += len(actions)
    return steps * batch / elapsed


def reference_steps_per_s(n: int, min_time: float = 0.3) -> float:
    """One environment stepped by the Python loop (its speed does not depend on the batch)."""
    rng = random.Random(0)
    p = PhysicsParams()
    pos = [[rng.uniform(-0.25, 0.25), rng.uniform(-1, -0.9)] for _ in range(n)]
    vel = [[0.0, 0.0] for _ in range(n)]
    steps, start = 0, time.perf_counter()
    while (elapsed := time.perf_counter() - start) < min_time:
        pos, vel = reference_step(pos, vel, [rng.randrange(N_ACTIONS) for _ in range(n)], p)
        steps += 1
    return steps / elapsed


def run(cases=CASES) -> dict:
    ref_cache: dict[int, float] = {}
    results = []
    for n, batch in cases:
        fast = batched_steps_per_s(n, batch)
        ref = ref_cache.setdefault(n, reference_steps_per_s(n))
        results.append({"n_agents": n, "batch": batch, "env_steps_per_s": round(fast, 1),
                        "reference_env_steps_per_s": round(ref, 1), "speedup": round(fast / ref, 1)})
    return {"threads": torch.get_num_threads(), "torch": torch.__version__, "results": results}


def format_table(report: dict) -> str:
    lines = ["| n agents | batch | env-steps/s | reference env-steps/s | speed-up |", "|---|---|---|---|---|"]
    for r in report["results"]:
        lines.append(f"| {r['n_agents']} | {r['batch']} | {r['env_steps_per_s']:,.0f} | "
                     f"{r['reference_env_steps_per_s']:,.0f} | {r['speedup']:,.0f}× |")
    return "\n".join(lines)


def main(as_json: bool = False) -> None:
    report = run()
    print(json.dumps(report, indent=2) if as_json else format_table(report))


if __name__ == "__main__":
    import sys

    main("--json" in sys.argv)
