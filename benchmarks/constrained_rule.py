"""How far a hand-made team gets under the paper's information constraints (only the leader knows the goal).

    python benchmarks/constrained_rule.py [--tune-n 6] [--without-pull] [--episodes 1000] [--json]

The oracle row of the tables tells every agent the goal, so it is a yardstick for the physics, not
for a leader–follower team. The rule of ``training.scripted.centroid_leader`` keeps the learned
teams' constraints (the leader steers the team's centroid to the goal; the followers, who never see
the goal, copy the leader's velocity, keep to the team's centroid and close on the leader). Its gains
are the best of its grid on tuning episodes of the training goal distribution at team size
``--tune-n`` (the controller ``centroid_leader`` is the n = 6 tuning), then tested on the
evaluation's test episodes (seeds 7000 / 7001 at n = 6, 7100 / 7101 at n = 12, as
``benchmarks/arrival.py``) at n = 6 and n = 12 — zero-shot at 12 when tuned at 6. For each goal set:
success, and which half of the success test the misses fail (the team's centroid beyond 0.15, or
some agent beyond 0.25·√(n/6)). ``--without-pull`` keeps k_p at 0 (followers that do not close on
the leader).
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tune-n", type=int, default=6, help="team size the gains are tuned at (default 6: n = 12 is zero-shot)")
    p.add_argument("--without-pull", action="store_true", help="k_p = 0: the followers do not close on the leader")
    p.add_argument("--episodes", type=int, default=1000, help="test episodes per goal set and team size")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import numpy as np
    import torch

    from sim.rollout import episode_metrics, rollout
    from sim.scenario import success_parts
    from training.goals import eval_scenario
    from training.scripted.centroid_leader import GRID, CentroidLeader, tune_centroid_leader

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    grid = {**GRID, "k_p": (0.0,)} if args.without_pull else GRID
    tuning = tune_centroid_leader(args.tune_n, grid)
    best = {k: tuning[0][k] for k in GRID}
    rule = CentroidLeader(**best)
    rows = []
    for n in (6, 12):
        for gs, top in (("region", 0), ("top", 1)):
            cfg = eval_scenario(n, gs)
            ep = rollout(rule, cfg, args.episodes, (7000 if n == 6 else 7100) + top)
            pos, goal = ep.positions.astype(np.float64)[:, -1], ep.goal.astype(np.float64)
            centroid_ok, agents_ok = success_parts(pos, goal, cfg)
            rows.append({"n_agents": n, "goal_set": gs, "success_rate": episode_metrics(ep)["success_rate"],
                         "fails_centroid": float((~centroid_ok).mean()), "fails_agents": float((~agents_ok).mean()),
                         "centroid_final_distance": float(np.linalg.norm(pos.mean(1) - goal, axis=-1).mean())})
    out = {"tune_n": args.tune_n, "gains": best, "grid_points": len(tuning),
           "seconds": round(time.perf_counter() - t0, 1), "rows": rows}
    if args.json:
        print(json.dumps(out, indent=2))
        return
    followers = "copying it" if args.without_pull else "copying and closing on it"
    print(f"centroid-steering leader, followers {followers}; gains tuned at n = {args.tune_n} "
          f"({len(tuning)} grid points): {out['gains']} ({out['seconds']:.0f} s)")
    print(f"{'n':>3s} {'goal set':8s} {'success':>8s} {'misses: centroid':>17s} {'agent':>6s} {'centroid d':>11s}")
    for r in rows:
        print(f"{r['n_agents']:3d} {r['goal_set']:8s} {r['success_rate']:8.3f} {r['fails_centroid']:17.3f} "
              f"{r['fails_agents']:6.3f} {r['centroid_final_distance']:11.3f}")


if __name__ == "__main__":
    main()
