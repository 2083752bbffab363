"""Do the followers close on their leader? A hand-made observer that names the agent the others move towards.

    python benchmarks/pull.py [--controllers naive,ours,...|CHECKPOINT] [--episodes 1000] [--n-agents 6] [--json]

``training.adversary.rules.most_approached`` sums, for each agent ``i``, over the episode's steps and
the other agents ``j``, the part of ``j``'s velocity that points at ``i``, and names the agent with the
largest: the one the team converges on. Positions only, no training, as the other hand-made rules. On the evaluation's test episodes (seeds 7000 in the paper's region and
7001 with the goal at the top), so that the figures sit beside the comparison table's. Chance is 1/n.
A team whose followers keep to their leader (the pull of ``centroid_leader``, which carries it to
n = 12) gives its leader away to this rule even when the leader moves at random; a team whose
followers keep to each other does not.
"""

from __future__ import annotations

import argparse
import json
import time


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--controllers", default="oracle,scripted_pd,centroid_leader,naive,ours,cotrained,robust",
                   help="comma-separated controller names or checkpoints (training.controllers.load_controller)")
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--n-agents", type=int, default=6)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import torch

    from training.adversary.data import rollout_episodes
    from training.adversary.rules import most_approached
    from training.controllers import load_controller

    torch.set_num_threads(args.threads)
    rows, start = {}, time.perf_counter()
    for name in args.controllers.split(","):
        ctrl = load_controller(name)
        row = {}
        for goal_set, offset in (("region", 0), ("top", 1)):
            ep = rollout_episodes(ctrl, args.episodes, n_agents=args.n_agents, goal_at_top=bool(offset), seed=7000 + offset)
            row[goal_set] = float((most_approached(ep.positions) == ep.leader).mean())
        rows[name] = row
    if args.json:
        print(json.dumps({"n_agents": args.n_agents, "episodes": args.episodes, "chance": 1 / args.n_agents,
                          "most_approached": rows}, indent=2))
        return
    print(f"most-approached rule, n = {args.n_agents}, {args.episodes} episodes per goal set (chance {1 / args.n_agents:.3f})")
    width = max(len(k) for k in rows)
    print(f"{'controller':<{width}}  region   top")
    for name, row in rows.items():
        print(f"{name:<{width}}  {row['region']:.3f}   {row['top']:.3f}")
    print(f"({time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()
