"""How far a hand-made rule gets under the paper's information constraints (only the leader knows the goal).

    python benchmarks/constrained_rule.py [--tune-n 6] [--without-pull] [--episodes 1000] [--json]

The oracle row of the tables tells every agent the goal, so it is a yardstick for the physics, not
for a leader–follower team. This rule keeps the constraints of the learned teams (followers never
see the goal; they see every agent's position and velocity and know which one leads, as the paper's
followers do; no communication):

- the leader steers the team's centroid, not itself, to the goal: u = k_l·(goal − c) − d_l·v_c;
- each follower copies the leader's velocity, keeps to the team and closes on the leader:
  u = k_v·v_leader − d·v + k_c·(c − p) + k_p·(p_leader − p);

discretised like Scripted PD (``training.scripted.scripted_pd.discretize``, no-op inside ``deadband``). Its gains are the
best of a grid (``GRID``) by success on tuning episodes of the training goal distribution at team
size ``--tune-n`` (seed 424242, as the oracle's tuning), then tested on the evaluation's test
episodes (seeds 7000 / 7001 at n = 6, 7100 / 7101 at n = 12, as ``benchmarks/arrival.py``) at n = 6
and n = 12 — zero-shot at 12 when tuned at 6. For each goal set: success, and which half of the
success test the misses fail (the team's centroid beyond 0.15, or some agent beyond 0.25·√(n/6)).
``--without-pull`` keeps k_p at 0 (followers that do not close on the leader).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time

GRID = {"k_l": (1.0, 2.0), "d_l": (0.5,), "k_v": (1.0, 2.0), "k_c": (0.5, 1.0, 2.0), "d": (0.5, 1.0), "k_p": (0.0, 0.5, 1.0),
        "deadband": (0.02, 0.1)}
TUNE_SEED, TUNE_EPISODES = 424242, 256


class CentroidLeaderRule:
    """The rule above; ``act`` is the common controller call (observations ``(B, n, 6)``)."""

    def __init__(self, k_l: float, d_l: float, k_v: float, k_c: float, d: float, k_p: float, deadband: float) -> None:
        self.k_l, self.d_l, self.k_v, self.k_c, self.d, self.k_p, self.deadband = k_l, d_l, k_v, k_c, d, k_p, deadband

    def act(self, obs, generator=None):
        from training.scripted.scripted_pd import discretize

        vel, pos = obs[..., 0:2], obs[..., 2:4]
        goal = obs[:, 0, 2:4] + obs[:, 0, 4:6]  # the leader's own observation: only it holds the goal
        centroid, v_centroid = pos.mean(1), vel.mean(1)
        u = self.k_v * vel[:, :1] - self.d * vel + self.k_c * (centroid.unsqueeze(1) - pos) + self.k_p * (pos[:, :1] - pos)
        u[:, 0] = self.k_l * (goal - centroid) - self.d_l * v_centroid
        return discretize(u, self.deadband)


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
    from training.goals import eval_scenario, training_scenario

    torch.set_num_threads(args.threads)
    t0 = time.perf_counter()
    tuning = []
    grid = {**GRID, "k_p": (0.0,)} if args.without_pull else GRID
    for gains in itertools.product(*grid.values()):
        m = episode_metrics(rollout(CentroidLeaderRule(*gains), training_scenario(args.tune_n), TUNE_EPISODES, TUNE_SEED))
        tuning.append((m["success_rate"], -m["mean_final_distance"], gains))
    best = max(tuning)[2]
    rule = CentroidLeaderRule(*best)
    rows = []
    for n in (6, 12):
        for gs, top in (("region", 0), ("top", 1)):
            cfg = eval_scenario(n, gs)
            ep = rollout(rule, cfg, args.episodes, (7000 if n == 6 else 7100) + top)
            pos, goal = ep.positions.astype(np.float64)[:, -1], ep.goal.astype(np.float64)
            centroid = np.linalg.norm(pos.mean(1) - goal, axis=-1)
            far = (np.linalg.norm(pos - goal[:, None], axis=-1) >= cfg.agent_radius_n).any(-1)
            rows.append({"n_agents": n, "goal_set": gs, "success_rate": episode_metrics(ep)["success_rate"],
                         "fails_centroid": float((centroid >= cfg.centroid_radius).mean()),
                         "fails_agents": float(far.mean()), "centroid_final_distance": float(centroid.mean())})
    out = {"tune_n": args.tune_n, "gains": dict(zip(GRID, best, strict=True)), "grid_points": len(tuning),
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
