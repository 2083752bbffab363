"""When each bundled team passes the success test: its success rate after every few steps, not only the last.

    python benchmarks/arrival.py [--episodes 1000] [--n-agents 6] [--controllers oracle,naive,...] [--json]

On the evaluation's test episodes (seeds 7000 in the paper's region and 7001 with the goal at the top
at n = 6, 7100 / 7101 at n = 12, as ``train all``'s evaluation with seed 0 draws them), so that the
last column is the comparison table's success (zero-shot n = 12 column for ``--n-agents 12``). The
success test is the one the tables use (``sim.scenario.team_success``) at each step. Also per goal
set: the leader's and the farthest follower's distance from the goal at the last step, and the
followers' lag: their mean distance from the goal minus the leader's, after 10, 20 and 30 steps (a
team whose followers wait to see where the leader goes); and which half of the success test the last
step fails: the team's centroid off the goal (its mean distance, and the share beyond
``centroid_radius``) or some agent beyond ``agent_radius_n`` (a team that stopped together, but beside
the goal, fails the first; a straggler the second).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

STEPS = (20, 30, 35, 40, 45, 50)
LAG_STEPS = (10, 20, 30)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--n-agents", type=int, default=6, choices=(6, 12))
    p.add_argument("--controllers", default="oracle,scripted_pd,zheng,naive,ours,cotrained,robust")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import numpy as np
    import torch

    from sim.scenario import success_parts, team_success
    from training.adversary.data import rollout_episodes
    from training.controllers import load_controller

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    base = 7000 if args.n_agents == 6 else 7100
    rows = []
    for name in (c.strip() for c in args.controllers.split(",") if c.strip()):
        ctrl = load_controller(name)
        for gs, top in (("region", False), ("top", True)):
            ep = rollout_episodes(ctrl, args.episodes, n_agents=args.n_agents, goal_at_top=top, seed=base + int(top))
            cfg = ep.scenario()
            pos, goal = ep.positions.astype(np.float64), ep.goal.astype(np.float64)
            ok = team_success(pos[:, 1:], goal[:, None, :], cfg)  # (E, T): after each step
            d = np.linalg.norm(pos - goal[:, None, None, :], axis=-1)  # (E, T+1, n)
            dist = d[:, -1]  # (E, n) at the last step
            e = np.arange(ep.n_episodes)
            follower = np.ones_like(dist, dtype=bool)
            follower[e, ep.leader] = False
            lead = d[e, :, ep.leader]  # (E, T+1)
            lag = (d.sum(-1) - lead) / (ep.n_agents - 1) - lead
            centroid = np.linalg.norm(pos[:, -1].mean(1) - goal, axis=-1)  # (E,)
            centroid_ok, agents_ok = success_parts(pos[:, -1], goal, cfg)
            rows.append({
                "controller": name, "goal_set": gs, "episodes": int(ep.n_episodes), "steps": ok.shape[1],
                "success_by_step": {str(s): float(ok[:, s - 1].mean()) for s in STEPS if s <= ok.shape[1]},
                "leader_final_distance": float(dist[e, ep.leader].mean()),
                "farthest_follower_final_distance": float(np.where(follower, dist, 0.0).max(1).mean()),
                "followers_lag": {str(t): float(lag[:, t].mean()) for t in LAG_STEPS},
                "centroid_final_distance": float(centroid.mean()),
                "fails_centroid": float((~centroid_ok).mean()),
                "fails_agents": float((~agents_ok).mean()),
            })
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"n_agents": args.n_agents, "seconds": round(seconds, 1), "rows": rows}, indent=2))
        return
    print(f"success test after each step, n = {args.n_agents}, {args.episodes} episodes per row ({seconds:.0f} s)")
    print(f"{'controller':11s} {'goal set':8s} " + " ".join(f"{'step ' + str(s):>8s}" for s in STEPS)
          + f" {'leader d':>9s} {'farthest follower d':>20s} {'centroid d':>10s} {'misses: centroid':>16s} {'agent':>6s}"
          + "   followers' lag at steps 10 / 20 / 30")
    for r in rows:
        by = r["success_by_step"]
        path = Path(r["controller"])  # a checkpoint shows by its name, a run's checkpoint.pt by its folder's
        label = r["controller"] if path.suffix != ".pt" else path.stem
        if path.name == "checkpoint.pt":  # a stage's folder inside a run folder: both names
            label = f"{path.parent.parent.name}/{path.parent.name}"
        print(f"{label:11s} {r['goal_set']:8s} " + " ".join(f"{by.get(str(s), float('nan')):8.3f}" for s in STEPS)
              + f" {r['leader_final_distance']:9.3f} {r['farthest_follower_final_distance']:20.3f}"
              + f" {r['centroid_final_distance']:10.3f} {r['fails_centroid']:16.3f} {r['fails_agents']:6.3f}"
              + "   " + " / ".join(f"{r['followers_lag'][str(t)]:.3f}" for t in LAG_STEPS))


if __name__ == "__main__":
    main()
