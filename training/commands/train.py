"""``leaderid train naive|ours|cotrained|robust|zheng|all`` and ``leaderid sweep``: the training stages."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from training.team.ppo import PPOConfig


def _team_sizes(text: str) -> list[int]:
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        sizes = []
    if not sizes or min(sizes) < 2:
        raise argparse.ArgumentTypeError(f"expected team sizes of at least 2 separated by commas, e.g. 4,5,6,7,8; got {text!r}")
    return sizes


def _lambda_range(text: str) -> tuple[float, float]:
    try:
        low, high = (float(part) for part in text.split(","))
    except ValueError:
        low = high = -1.0
    if not 0 < low <= high:
        raise argparse.ArgumentTypeError(f"expected LOW,HIGH with 0 < LOW <= HIGH, e.g. 1,20; got {text!r}")
    return low, high


def _ppo_arguments(p: argparse.ArgumentParser) -> None:
    from training.team.ppo import PPOConfig

    d = PPOConfig()
    p.add_argument("--frames", type=int, default=d.frames, help=f"environment frames (default {d.frames:,}; the paper used 1e6)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/{task}__{algo}__{seed}__{time})")
    p.add_argument("--n-envs", type=int, default=d.n_envs, help="parallel environments")
    p.add_argument("--init", default=None, help="start from the weights of this policy checkpoint (fine-tuning)")
    p.add_argument("--lr", type=float, default=d.lr, help="Adam learning rate")
    p.add_argument("--ent-coef", type=float, default=d.ent_coef, help="entropy bonus weight")
    p.add_argument("--blind-followers", action="store_true",
                   help="the variant whose followers are not told who leads (not the paper's policy; see training/team/policy.py)")
    p.add_argument("--mimic-coef", type=float, default=0.0,
                   help="with --blind-followers: weight of KL(leader's policy || a follower's in its place) in the loss (default 0)")
    p.add_argument("--ppo-epochs", type=int, default=d.epochs, help=f"passes over each rollout (default {d.epochs})")
    p.add_argument("--bf16", action=argparse.BooleanOptionalAction, default=False,
                   help="bfloat16 autocast for the network (default off: fp32 results do not depend on the CPU)")
    p.add_argument("--top-goal-share", type=float, default=d.top_goal_share,
                   help="share of training episodes with the goal at the top, the rest in the paper's region "
                        f"(default {d.top_goal_share}: every method's training distribution, training/goals.py)")
    p.add_argument("--team-progress", type=float, default=d.team_progress,
                   help="share of each agent's progress reward replaced by the team's mean progress (default 0, the paper's)")
    p.add_argument("--bonus-centroid-radius", type=float, default=None,
                   help="training only: the +50 bonus needs the team's centroid this close to the goal (default: the "
                        "success test's 0.15); tests keep the success test")
    p.add_argument("--value-warmup", type=int, default=0, metavar="U",
                   help="first U updates train only the value heads (with --init from imitated weights; default 0)")
    p.add_argument("--team-sizes", type=_team_sizes, default=None,
                   help="team sizes to cycle over the updates, e.g. 4,5,6,7,8 (default: 6 only)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's choice; 1 when sharing the CPU)")
    p.add_argument("--eval-episodes", type=int, default=1000,
                   help="test episodes at the end (n = 6 and 12, both goal sets)")


def naive_arguments(p: argparse.ArgumentParser) -> None:
    _ppo_arguments(p)


def _identity_arguments(p: argparse.ArgumentParser, algo: str) -> None:
    _ppo_arguments(p)
    p.add_argument("--adversary", default="scalable_lstm",
                   help="adversary name or checkpoint (default: the bundled Scalable-LSTM trained on Naive MARL)")
    p.add_argument("--lambda-mu", type=float, default=1.0, help="weight λ_μ of the identity-hiding reward")
    from training.team.hiding import SIGNALS

    p.add_argument("--hiding-signal", choices=SIGNALS, default=SIGNALS[0],
                   help="per step: −λ_μ when the adversary names the leader (indicator, the paper's) or −λ_μ × its "
                        "probability of the leader above chance (prob)")
    p.add_argument("--hiding-target", type=float, default=None, metavar="ACC",
                   help="adapt λ_μ after every rollout (starting from --lambda-mu) so that the adversary names the "
                        "leader at the last step of about ACC of the training episodes (default: λ_μ fixed)")
    p.add_argument("--lambda-rate", type=float, default=0.1,
                   help="with --hiding-target: log λ_μ moves by this × (accuracy − ACC) per rollout (default 0.1)")
    p.add_argument("--lambda-range", type=_lambda_range, default=(1.0, 20.0), metavar="LOW,HIGH",
                   help="with --hiding-target: the bounds of λ_μ (default 1,20)")
    p.set_defaults(algo=algo)


def ours_arguments(p: argparse.ArgumentParser) -> None:
    _identity_arguments(p, "ours")


def cotrained_arguments(p: argparse.ArgumentParser) -> None:
    _identity_arguments(p, "cotrained")


def robust_arguments(p: argparse.ArgumentParser) -> None:
    from training.team.robust import AGGREGATES, REWARDS, RobustConfig

    d = RobustConfig()
    _ppo_arguments(p)
    p.add_argument("--hiding-weight", type=float, default=d.hiding_weight, help=f"λ, the most a step can cost (default {d.hiding_weight})")
    p.add_argument("--hiding-reward", choices=REWARDS, default=d.reward, help=f"per-step penalty (default {d.reward})")
    p.add_argument("--aggregate", choices=AGGREGATES, default=d.aggregate, help=f"over the population (default {d.aggregate})")
    p.add_argument("--observers", default=",".join(d.observers), help=f"architectures of the population (default {','.join(d.observers)})")
    p.add_argument("--observer-steps", type=int, default=d.observer_steps, help=f"observer steps per team update (default {d.observer_steps})")
    p.add_argument("--replay", type=int, default=d.replay, help=f"rollouts kept for the observers (default {d.replay})")
    p.add_argument("--reset-every", type=int, default=d.reset_every, help=f"updates between re-initialisations (default {d.reset_every}; 0: never)")
    p.add_argument("--warmup-steps", type=int, default=d.warmup_steps,
                   help=f"steps a re-initialised observer trains on the replay before it rewards again (default {d.warmup_steps})")


def imitate_arguments(p: argparse.ArgumentParser) -> None:
    from training.team.imitation import CLONE, ImitationConfig

    d = ImitationConfig()
    p.add_argument("--teacher", default=d.teacher, help=f"controller name or checkpoint to learn from (default {d.teacher}: "
                                                        "training/scripted/centroid_leader.py)")
    p.add_argument("--episodes", type=int, default=d.episodes, help=f"teacher episodes of the first round (default {d.episodes})")
    p.add_argument("--rounds", type=int, default=d.rounds, help=f"DAgger rounds on the learner's own episodes (default {d.rounds})")
    p.add_argument("--round-episodes", type=int, default=d.round_episodes, help=f"episodes per DAgger round (default {d.round_episodes})")
    p.add_argument("--epochs", type=int, default=d.epochs, help=f"passes over the data after each round (default {d.epochs})")
    p.add_argument("--clone", choices=CLONE, default=d.clone,
                   help=f"whose actions to fit: all agents' or the followers' only, the leader left to the PPO stage (default {d.clone})")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/goal__imitation__SEED__TIME)")
    p.add_argument("--threads", type=int, default=0, help="torch threads (default: torch's choice; 1 when sharing the CPU)")
    p.add_argument("--eval-episodes", type=int, default=1000, help="test episodes at the end (n = 6 and 12, both goal sets)")


def zheng_arguments(p: argparse.ArgumentParser) -> None:
    from training.zheng.ga import GAConfig

    d = GAConfig()
    p.add_argument("--generations", type=int, default=d.generations, help=f"GA generations (default {d.generations})")
    p.add_argument("--seed", type=int, default=0, help="seed of the GA, the CNN and the episodes (default 0)")
    p.add_argument("--out", default=None, help="run folder (default runs/leader_follower__zheng__SEED__TIME)")
    p.add_argument("--population", type=int, default=d.population, help=f"genomes per generation (default {d.population})")
    p.add_argument("--episodes", type=int, default=d.episodes,
                   help=f"episodes per genome and generation (default {d.episodes}); the population runs as one batch")
    p.add_argument("--crossover", type=float, default=d.crossover, help=f"crossover probability (default {d.crossover})")
    p.add_argument("--mutation", type=float, default=d.mutation, help=f"per-gene mutation probability (default {d.mutation})")
    p.add_argument("--beta", type=float, default=d.beta, help=f"task weight once the task is good (default {d.beta})")
    p.add_argument("--task-poor", type=float, default=d.task_poor,
                   help=f"the task objective above which only the task counts (default {d.task_poor})")
    p.add_argument("--initial", default=None, help="genome JSON to seed the first population with (e.g. training/bundled/zheng.json)")
    p.add_argument("--top-goal-share", type=float, default=d.top_goal_share,
                   help=f"share of episodes with the goal at the top, the rest in the paper's region (default "
                        f"{d.top_goal_share}: every method's training distribution, training/goals.py)")
    p.add_argument("--training-goals", action="store_true", help="the paper's region only (same as --top-goal-share 0)")
    p.add_argument("--eval-episodes", type=int, default=d.eval_episodes, help=f"test episodes of the best genome (default {d.eval_episodes})")
    p.add_argument("--threads", type=int, default=0, help="torch CPU threads (default: torch's choice; 1 when sharing the CPU)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def all_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--budget", default="default", choices=["default", "bundled", "paper", "smoke"],
                   help="default: the README's; bundled: the bundled set's chain (every learned method from one followers-only "
                        "imitation, in 2M-frame segments); paper: 1e6 PPO frames and 200 adversary epochs; smoke: a couple of minutes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="run folder (default runs/goal__all__{seed}__{budget})")
    p.add_argument("--threads", type=int, default=0, help="torch threads (1 when sharing the CPU)")
    p.add_argument("--skip-zheng", action="store_true", help="leave out the Zheng et al. GA baseline")
    p.add_argument("--skip-robust", action="store_true",
                   help="leave out the robust stage (issue 15's method): the chain of the paper's four methods")
    p.add_argument("--stop-after", default=None, metavar="STAGE",
                   help="stop once this stage is done (imitation, naive, adversary, ours, cotrained, robust, zheng, table, evaluation); "
                        "the same command without it resumes")
    p.add_argument("--processes", type=int, default=1,
                   help="processes sharing the run folder (default 1): each takes the stages no other one holds; "
                        "workers beyond the first log to RUN/worker-K.log. Use one per core, with --threads 1")


def sweep_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep_file", metavar="SWEEP.toml")
    p.add_argument("--out", default=None, help="sweep folder (default runs/sweeps/NAME)")
    p.add_argument("--ray-address", default=None, help="a running Ray cluster (default: a local Ray on this machine)")
    p.add_argument("--num-cpus", type=int, default=None, help="local Ray: points run at once (default: every core)")
    p.add_argument("--threads", type=int, default=1, help="torch threads per point (default 1)")
    p.add_argument("--store", default=None, metavar="DIR",
                   help="keep every finished point's result in DIR (a folder to commit) and skip the points it holds; "
                        "the frontier's is training/sweeps/results/frontier")
    p.add_argument("--only", action="append", default=None, metavar="PATTERN",
                   help="run only the unfinished points whose label matches this shell pattern, e.g. 'robust_*__seed2' "
                        "(repeatable; the labels are the run folders' names under OUT/points)")
    p.add_argument("--max-points", type=int, default=None, metavar="K",
                   help="run at most K unfinished points (in the sweep file's order) and stop; the rest wait for the "
                        "next run (a session that cannot fit them all)")


def _ppo_config(args: argparse.Namespace) -> PPOConfig:
    from training.team.ppo import PPOConfig

    return PPOConfig(frames=args.frames, seed=args.seed, n_envs=args.n_envs, threads=args.threads, lr=args.lr,
                     ent_coef=args.ent_coef, epochs=args.ppo_epochs, bf16=args.bf16,
                     followers_know_leader=not args.blind_followers, mimic_coef=args.mimic_coef, top_goal_share=args.top_goal_share,
                     team_sizes=args.team_sizes, team_progress=args.team_progress,
                     bonus_centroid_radius=args.bonus_centroid_radius, value_warmup=args.value_warmup)


def _print_stage(run_dir, m: dict, trained: str) -> None:
    print(f"run folder: {run_dir}")
    print(trained)
    for key, e in m["eval"].items():
        print(f"  {key}: success {e['success_rate']:.3f}, task reward {e['task_reward']:.1f}")


def train_naive(args: argparse.Namespace) -> int:
    from training.team.stage import initial_policy, run_ppo_stage

    if args.frames < 1:
        raise ValueError(f"--frames must be positive, got {args.frames}")
    run_dir, m = run_ppo_stage("naive", _ppo_config(args), args.out, args.eval_episodes, policy=initial_policy(args.init))
    _print_stage(run_dir, m, f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s "
                             f"(rollout {m['rollout_frames_per_s']:,} frames/s, update {m['update_frames_per_s']:,} frames/s)")
    return 0


def train_imitate(args: argparse.Namespace) -> int:
    from training.team.imitation import ImitationConfig, run_imitation

    cfg = ImitationConfig(teacher=args.teacher, episodes=args.episodes, rounds=args.rounds, round_episodes=args.round_episodes,
                          epochs=args.epochs, clone=args.clone, seed=args.seed, threads=args.threads)
    run_dir, m = run_imitation(cfg, args.out, args.eval_episodes)
    _print_stage(run_dir, m, f"imitated {cfg.teacher} in {m['train_seconds']:.0f} s ({m['rounds'][-1]['samples']:,} team "
                             f"samples; agreement with the teacher {m['agreement']:.3f})")
    print(f"next: leaderid train naive --init {run_dir / 'checkpoint.pt'} --value-warmup 10")
    return 0


def train_robust(args: argparse.Namespace) -> int:
    from training.team.robust import ObserverPopulation, RobustConfig
    from training.team.stage import initial_policy, run_ppo_stage

    rc = RobustConfig(hiding_weight=args.hiding_weight, reward=args.hiding_reward, aggregate=args.aggregate,
                      observers=tuple(o.strip() for o in args.observers.split(",") if o.strip()),
                      observer_steps=args.observer_steps, replay=args.replay, reset_every=args.reset_every,
                      warmup_steps=args.warmup_steps, blind_followers=args.blind_followers, seed=args.seed)
    population = ObserverPopulation(rc)
    run_dir, m = run_ppo_stage("robust", _ppo_config(args), args.out, args.eval_episodes, policy=initial_policy(args.init),
                               extra_reward=population, on_update=population.on_update)
    population.save(run_dir / "observers")
    _print_stage(run_dir, m, f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s; observers on the last rollouts: "
                 + ", ".join(f"{k} {v:.3f}" for k, v in population.summary()["last10"].items() if k.endswith("final_accuracy")))
    print(f"next: leaderid observe --controller {run_dir / 'checkpoint.pt'} --goal-at-top")
    return 0


def train_identity(args: argparse.Namespace) -> int:
    import copy
    import json
    from dataclasses import asdict

    from training.adversary.networks import load_adversary, save_adversary
    from training.team.hiding import AdversaryCoTrainer, HidingTarget, IdentityHidingReward
    from training.team.stage import initial_policy, run_ppo_stage

    target = None
    if args.hiding_target is not None:  # checked before anything loads: a bad target fails at once
        target = HidingTarget(args.hiding_target, rate=args.lambda_rate, low=args.lambda_range[0], high=args.lambda_range[1])
    adversary = copy.deepcopy(load_adversary(args.adversary))
    cotrainer = AdversaryCoTrainer(adversary, seed=args.seed) if args.algo == "cotrained" else None
    hiding = IdentityHidingReward(adversary, lam=args.lambda_mu, signal=args.hiding_signal, target=target)

    def on_update(update, ro):
        if cotrainer is not None:
            cotrainer(update, ro)
        return hiding.on_update(update, ro)

    run_dir, m = run_ppo_stage(args.algo, _ppo_config(args), args.out, args.eval_episodes, policy=initial_policy(args.init),
                               extra_reward=hiding, on_update=on_update)
    if cotrainer is not None:
        save_adversary(run_dir / "adversary.pt", adversary, metrics={"history": cotrainer.history[-5:]})
    summary = {"lambda_start": args.lambda_mu, "lambda_final": hiding.lam, "signal": args.hiding_signal,
               "target": None if target is None else asdict(target)}
    (run_dir / "hiding.json").write_text(json.dumps(summary, indent=2))
    _print_stage(run_dir, m, f"trained {m['frames']:,} frames in {m['train_seconds']:.0f} s")
    if target is not None:
        print(f"λ_μ {args.lambda_mu:g} → {hiding.lam:.3f} (to go on from here: --init {run_dir / 'checkpoint.pt'} "
              f"--lambda-mu {hiding.lam:.3f})")
    return 0


def train_zheng(args: argparse.Namespace) -> int:
    from pathlib import Path

    from training.runs import make_run_dir
    from training.zheng.flocking import genes_to_dict, load_genome_controller
    from training.zheng.ga import GAConfig
    from training.zheng.stage import train_zheng as run_ga

    initial = None
    if args.initial is not None:
        initial = genes_to_dict(load_genome_controller(Path(args.initial)).genes[0])
    cfg = GAConfig(generations=args.generations, seed=args.seed, population=args.population, episodes=args.episodes,
                   crossover=args.crossover, mutation=args.mutation, beta=args.beta, task_poor=args.task_poor,
                   top_goal_share=0.0 if args.training_goals else args.top_goal_share, eval_episodes=args.eval_episodes, threads=args.threads,
                   initial=initial)
    cfg.validate()
    run_dir = make_run_dir("leader_follower", "zheng", args.seed, args.out)
    result = run_ga(cfg, run_dir, progress=not args.no_progress)
    m = result.metrics
    print(f"wrote {run_dir}/genome.json (use it as --controller {run_dir}/genome.json) and {run_dir}/cnn.pt")
    for goal_set in ("region", "top"):
        r = m[goal_set]
        print(f"  {goal_set}: success {r['success_rate']:.3f} on {m['eval_episodes']} test episodes (n={m['n_agents']}); "
              f"co-trained CNN accuracy {r.get('cnn_accuracy', float('nan')):.3f}")
    print(f"  trained in {m.get('train_seconds', float('nan'))} s")
    return 0


def train_all(args: argparse.Namespace) -> int:
    import subprocess
    import sys
    import time
    from pathlib import Path

    from training.pipeline.train_all import run_pipeline

    if args.processes < 1:
        raise ValueError(f"--processes must be >= 1, got {args.processes}")
    out = Path(args.out or f"runs/goal__all__{args.seed}__{args.budget}")
    start = time.perf_counter()
    workers = []
    if args.processes > 1:
        # The same command without --processes, on the same folder: the stages' claims share the work.
        out.mkdir(parents=True, exist_ok=True)
        command = [sys.executable, "-m", "app.cli", "train", "all", "--budget", args.budget, "--seed", str(args.seed),
                   "--out", str(out), "--threads", str(args.threads)]
        command += ["--skip-zheng"] if args.skip_zheng else []
        command += ["--skip-robust"] if args.skip_robust else []
        command += ["--stop-after", args.stop_after] if args.stop_after else []
        for k in range(2, args.processes + 1):
            log = open(out / f"worker-{k}.log", "a")  # noqa: SIM115 (the worker writes it until it ends)
            workers.append((k, subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT), log))
            print(f"worker {k}: pid {workers[-1][1].pid}, log {out / f'worker-{k}.log'}", flush=True)
    try:
        run = run_pipeline(out, args.budget, args.seed, threads=args.threads, skip_zheng=args.skip_zheng,
                           stop_after=args.stop_after, skip_robust=args.skip_robust)
    finally:
        failed = []
        for k, proc, log in workers:
            if proc.wait() != 0:
                failed.append(f"worker {k} (exit {proc.returncode}, see {out / f'worker-{k}.log'})")
            log.close()
    if failed:
        raise ValueError(f"{', '.join(failed)} failed; run the same command again to resume")
    print(f"pipeline done: {run} in {time.perf_counter() - start:.0f} s wall\nnext: leaderid report {run}")
    return 0


def sweep(args: argparse.Namespace) -> int:
    from training.pipeline.sweep import run_sweep

    out = run_sweep(args.sweep_file, args.out, args.ray_address, args.num_cpus, args.threads, store=args.store,
                    only=args.only, max_points=args.max_points)
    print(f"sweep done: {out}\nnext: leaderid report RUN_DIR --sweep {args.store or out}")
    return 0
