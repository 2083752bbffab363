"""Do the followers close on their leader, and what does it buy at n = 12? The most-approached rule against success.

    python benchmarks/pull.py [--controllers naive,ours,...|CHECKPOINT] [--rule-pulls 0,0.25,0.5,1,2]
                              [--episodes 1000] [--plot FILE.png] [--json]

``training.adversary.rules.most_approached`` sums, for each agent ``i``, over the episode's steps and
the other agents ``j``, the part of ``j``'s velocity that points at ``i``, and names the agent with the
largest: the one the team converges on. Positions only, no training, as the other hand-made rules;
chance is 1/6. For each controller: that rule's accuracy at n = 6, and success at n = 6 and zero-shot
n = 12, on the evaluation's test episodes (seeds 7000 / 7001 at n = 6, 7100 / 7101 at n = 12, the
paper's region / the goal at the top, as ``benchmarks/arrival.py``), so the figures sit beside the
comparison table's.

``--rule-pulls`` adds the rule of ``training.scripted.centroid_leader`` at each pull gain k_p (how
hard its followers close on the leader; the other gains the best of its grid at n = 6 for that k_p,
as ``benchmarks/constrained_rule.py`` tunes them): a measured trade-off between a large team's success
and a leader that the followers give away. ``--plot`` draws n = 12 success against the rule's accuracy
(goal at the top) for every row.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

GOAL_SETS = (("region", 0), ("top", 1))


def measure(ctrl, episodes: int) -> dict[str, dict[str, float]]:
    from sim.rollout import episode_metrics
    from training.adversary.data import rollout_episodes
    from training.adversary.rules import most_approached

    row = {}
    for goal_set, top in GOAL_SETS:
        ep = rollout_episodes(ctrl, episodes, goal_at_top=bool(top), seed=7000 + top)
        big = rollout_episodes(ctrl, episodes, n_agents=12, goal_at_top=bool(top), seed=7100 + top)
        row[goal_set] = {"most_approached": float((most_approached(ep.positions) == ep.leader).mean()),
                         "success_n6": episode_metrics(ep)["success_rate"], "success_n12": episode_metrics(big)["success_rate"]}
    return row


def plot(rows: dict[str, dict], path: Path) -> Path:
    from training.figures import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.6))
    rule = [(k, v["top"]) for k, v in rows.items() if k.startswith("centroid_leader k_p=")]
    if rule:
        ax.plot([r["most_approached"] for _, r in rule], [r["success_n12"] for _, r in rule], "o", color="0.4",
                label="centroid_leader at pull gain k_p (the other gains re-tuned)")
        for k, r in rule:
            ax.annotate(k.split("=")[1], (r["most_approached"], r["success_n12"]), textcoords="offset points", xytext=(4, -10),
                        fontsize=8, color="0.3")
    for k, v in rows.items():
        if not k.startswith("centroid_leader k_p="):
            ax.plot(v["top"]["most_approached"], v["top"]["success_n12"], "s")
            ax.annotate(Path(k).parent.name or k, (v["top"]["most_approached"], v["top"]["success_n12"]),
                        textcoords="offset points", xytext=(4, 3), fontsize=8)
    ax.axvline(1 / 6, color="0.7", ls=":", label="chance (1/6)")
    ax.axhline(0.8, color="0.7", ls="--", label="issue 14's n = 12 target")
    ax.set_xlabel("most-approached rule finds the leader (n = 6, goal at the top)")
    ax.set_ylabel("success, zero-shot n = 12 (goal at the top)")
    ax.set_xlim(0, 1.02)
    ax.set_ylim(0, 1.02)
    ax.legend(fontsize=8, loc="lower right")
    return save_figure(fig, path, dpi=130)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--controllers", default="oracle,scripted_pd,centroid_leader,naive,ours,cotrained,robust",
                   help="comma-separated controller names or checkpoints (training.controllers.load_controller)")
    p.add_argument("--rule-pulls", default="", help="comma-separated pull gains k_p of centroid_leader to add (e.g. 0,0.5,1,2)")
    p.add_argument("--episodes", type=int, default=1000, help="test episodes per goal set and team size")
    p.add_argument("--plot", type=Path, default=None, help="write the trade-off plot (PNG) here")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--json", action="store_true")
    args = p.parse_args()
    try:
        pulls = [float(k) for k in args.rule_pulls.split(",") if k.strip()]
    except ValueError:
        p.error(f"--rule-pulls takes comma-separated numbers, got {args.rule_pulls!r}")

    import torch

    from training.controllers import load_controller
    from training.scripted.centroid_leader import GRID, CentroidLeader, tune_centroid_leader

    torch.set_num_threads(args.threads)
    rows, start = {}, time.perf_counter()
    for name in [c for c in args.controllers.split(",") if c]:
        rows[name] = measure(load_controller(name), args.episodes)
    for k_p in pulls:
        best = tune_centroid_leader(6, {**GRID, "k_p": (k_p,)})[0]
        rows[f"centroid_leader k_p={k_p:g}"] = measure(CentroidLeader(**{k: best[k] for k in GRID}), args.episodes)
    if args.plot:
        plot(rows, args.plot)
    if args.json:
        print(json.dumps({"episodes": args.episodes, "chance": 1 / 6, "rows": rows}, indent=2))
        return
    print(f"most-approached rule (n = 6; chance 0.167) and success, {args.episodes} episodes per goal set and team size")
    width = max(len(k) for k in rows)
    print(f"{'controller':<{width}}  {'rule: region':>12} {'top':>6}  {'n6 region':>9} {'top':>6}  {'n12 region':>10} {'top':>6}")
    for name, r in rows.items():
        g, t = r["region"], r["top"]
        print(f"{name:<{width}}  {g['most_approached']:12.3f} {t['most_approached']:6.3f}  {g['success_n6']:9.3f} "
              f"{t['success_n6']:6.3f}  {g['success_n12']:10.3f} {t['success_n12']:6.3f}")
    print(f"({time.perf_counter() - start:.0f} s{'; plot: ' + str(args.plot) if args.plot else ''})")


if __name__ == "__main__":
    main()
