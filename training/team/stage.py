"""One PPO training stage into a run folder: train, test at n = 6 and 12, save checkpoint, metrics and learning curve."""

from __future__ import annotations

import json
from pathlib import Path

from training.team.ppo import PPOConfig


def evaluate_policy(controller, episodes: int, seed: int = 0) -> dict:
    """Task metrics at n = 6 and zero-shot n = 12 on both goal sets: keys ``n6_region``, ``n6_top``, ..."""
    from sim.rollout import episode_metrics, rollout
    from training.goals import EVAL_GOAL_SETS, eval_scenario

    return {f"n{n}_{gs}": episode_metrics(rollout(controller, eval_scenario(n, gs), episodes, seed))
            for n in (6, 12) for gs in EVAL_GOAL_SETS}


def plot_learning_curve(history: list[dict], path: Path, title: str) -> Path:
    from training.figures import pyplot, save_figure

    plt = pyplot()
    frames = [h["frames"] for h in history]
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot(frames, [h["charts/task_return"] for h in history], label="task return")
    if any(h.get("charts/extra_return") for h in history):
        ax[0].plot(frames, [h["charts/extra_return"] for h in history], label="identity-hiding return")
    ax[0].set_xlabel("environment frames")
    ax[0].set_ylabel("per-agent return (training rollouts)")
    ax[0].legend()
    lams = [h.get("hiding/lambda") for h in history]
    if any(lam is not None for lam in lams) and len({lam for lam in lams if lam is not None}) > 1:  # λ_μ adapted
        twin = ax[0].twinx()
        twin.plot(frames, [float("nan") if lam is None else lam for lam in lams], color="0.5", lw=1, ls="--")
        twin.set_ylabel("λ_μ (dashed)")
    ax[1].plot(frames, [h["charts/success_rate"] for h in history], label="team success (stochastic policy)")
    # The robust stage logs each observer's accuracy on every rollout before it trains on it.
    for key in sorted({k for h in history for k in h if k.endswith("/final_accuracy")}):
        ax[1].plot(frames, [h.get(key, float("nan")) for h in history], lw=1,
                   label=key.split("/")[0].split("_", 1)[1] + " accuracy (before training on the rollout)")
    for gs, marker in (("region", "o"), ("top", "s")):  # checkpoint selection's greedy validations
        points = [(h["frames"], h[f"select/success_{gs}"]) for h in history if f"select/success_{gs}" in h]
        if points:
            ax[1].plot(*zip(*points, strict=True), marker, ms=3, label=f"validation success, {gs} (greedy)")
    ax[1].set_ylim(-0.02, 1.02)
    ax[1].set_xlabel("environment frames")
    ax[1].legend(fontsize=7)
    fig.suptitle(title)
    return save_figure(fig, path, dpi=120)


def run_ppo_stage(algo: str, cfg: PPOConfig, out: str | None, eval_episodes: int, extra_reward=None,
                  on_update=None, policy=None) -> tuple[Path, dict]:
    """Train, save the checkpoint, curve and metrics into the run folder; return (folder, metrics)."""
    from training.provenance import pin_commit
    from training.runs import ScalarLogger, make_run_dir, run_logger, write_config
    from training.team.policy import PolicyController
    from training.team.ppo import save_policy, train_ppo

    pin_commit()  # the checkpoint's provenance names the commit training started from
    run_dir = make_run_dir("goal", algo, cfg.seed, out)
    write_config(run_dir, cfg)
    log = run_logger(run_dir)
    log.info("training %s: %s", algo, cfg)
    scalars = ScalarLogger(run_dir)
    result = train_ppo(cfg, extra_reward=extra_reward, logger=scalars, desc=f"train {algo}", on_update=on_update,
                       policy=policy)
    scalars.close()
    metrics = {"train_seconds": round(result.seconds, 1), "frames": cfg.updates * cfg.frames_per_update,
               "rollout_frames_per_s": round(result.rollout_frames_per_s), "update_frames_per_s": round(result.update_frames_per_s),
               "params": result.policy.num_params()}
    if result.selection is not None:  # which update's weights were kept, and every validation
        metrics["selection"] = result.selection
    metrics["eval"] = evaluate_policy(PolicyController(result.policy, name=algo), eval_episodes)
    save_policy(run_dir / "checkpoint.pt", result.policy, cfg, algo, metrics)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    (run_dir / "history.json").write_text(json.dumps(result.history, default=float))  # a chain of segments draws them all
    plot_learning_curve(result.history, run_dir / "learning_curve.png", f"{algo}: PPO, {metrics['frames']:,} frames")
    log.info("done: %s", json.dumps(metrics))
    return run_dir, metrics


def initial_policy(path: str | None):
    """The trainable policy of a checkpoint to start from (fine-tuning), or None to start fresh."""
    if path is None:
        return None
    from training.team.policy import PolicyController

    return PolicyController.from_checkpoint(path).policy.train()
