"""How well an observer that knows a learned team's follower head finds its leader (issue 15's bound).

    python benchmarks/whitebox_bound.py [--episodes 1000] [--teams naive,ours,cotrained,robust] [--json]

For every bundled learned team, both goal sets (the evaluation's test seeds: 7000 in the paper's
region, 7001 with the goal at the top) and both ways of acting (greedy, as every evaluation, and
sampled from the policy): the success rate of those episodes and the white-box observer's accuracy
at the final step and at step 20 with 95 % intervals (``training/adversary/whitebox.py``; the same
figure as ``leaderid observe --controller TEAM --observer whitebox [--execution sampled]``, which uses
the observe command's seeds), and the share of actions recovered from positions. For greedy rows,
where the leader shows (``leak_decomposition``): over every wrong hypothesis "slot j leads", the mean
number of the real leader's 50 actions that a follower would not take, and of the other followers'
actions that they would not take if they followed j; the true hypothesis explains every action.
``--goal-search``: sampled rows also get ``goal_search_observer``, which knows the leader head too
and marginalises it over a grid of goals (21 at the top, 11 × 5 over the paper's region).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=1000)
    p.add_argument("--teams", default="naive,ours,cotrained,robust")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--goal-search", action="store_true",
                   help="sampled rows also get the observer that knows both heads and searches over goals "
                        "(goal_search_observer)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    from sim.rollout import episode_metrics
    from training.adversary.data import rollout_episodes
    from training.adversary.whitebox import goal_search_observer, whitebox_observer
    from training.controllers import load_controller
    from training.team.policy import PolicyController

    rows = []
    t0 = time.perf_counter()
    for name in [t.strip() for t in args.teams.split(",") if t.strip()]:
        team = load_controller(name)
        if not isinstance(team, PolicyController):
            raise SystemExit(f"{name} is not a learned team; the white-box observer needs a follower head")
        for execution in ("greedy", "sampled"):
            ctrl = team if execution == "greedy" else PolicyController(team.policy, greedy=False, name=name)
            for goal_set, top in (("region", False), ("top", True)):
                ep = rollout_episodes(ctrl, args.episodes, goal_at_top=top, seed=7000 + int(top))
                wb = whitebox_observer(team.policy, ep, execution, leak=execution == "greedy")
                rows.append({"team": name, "execution": execution, "goal_set": goal_set,
                             "success_rate": episode_metrics(ep)["success_rate"], "leak": None, "goal_search": None,
                             **{k: v for k, v in wb.items() if k not in ("observer", "execution", "accuracy_per_step")}})
                if args.goal_search and execution == "sampled":
                    gs = goal_search_observer(team.policy, ep, points=21 if top else 11)
                    rows[-1]["goal_search"] = {k: gs[k] for k in ("accuracy", "ci95", "accuracy_step20", "goals")}
    seconds = time.perf_counter() - t0
    if args.json:
        print(json.dumps({"episodes": args.episodes, "seconds": round(seconds, 1), "rows": rows}, indent=2))
        return
    print(f"white-box observer, {args.episodes} episodes per row, chance 0.167 ({seconds:.0f} s)")
    print(f"{'team':10s} {'acts':8s} {'goal set':8s} {'success':>8s} {'final step':>22s} {'step 20':>22s} {'actions':>8s}"
          f" {'leader / followers unexplained under a wrong hypothesis (true: 0)':>20s}")
    for r in rows:
        leak = r["leak"]
        where = (f"{leak['leader_unexplained_mean']:.1f} / {leak['followers_unexplained_mean']:.1f} "
                 f"(true {leak['true_hypothesis_unexplained_mean']:.1f})") if leak else ""
        if r["goal_search"]:
            g = r["goal_search"]
            where = f"both heads, {g['goals']} goals: {g['accuracy']:.3f}, step 20 {g['accuracy_step20']:.3f}"
        team = Path(r["team"])  # a checkpoint path shows by its name, a run's checkpoint.pt by its folder's
        label = r["team"] if team.suffix != ".pt" else team.parent.name if team.stem == "checkpoint" else team.stem
        print(f"{label:10s} {r['execution']:8s} {r['goal_set']:8s} {r['success_rate']:8.3f} "
              f"{r['accuracy']:.3f} [{r['ci95'][0]:.3f}, {r['ci95'][1]:.3f}]  "
              f"{r['accuracy_step20']:.3f} [{r['ci95_step20'][0]:.3f}, {r['ci95_step20'][1]:.3f}]  {r['action_recovery']:8.4f}"
              f"  {where}")


if __name__ == "__main__":
    main()
