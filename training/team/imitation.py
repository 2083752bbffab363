"""Behaviour cloning of a teacher team into the paper's policy network, with DAgger rounds.

``leaderid train imitate [--teacher centroid_leader]``: the first round rolls the teacher out on the
training goal distribution and fits the policy's action heads (every agent's, or with ``--clone
followers`` only the followers'; cross-entropy on the teacher's discrete actions); each later round
rolls the *learner* out (sampled actions), labels the states it reaches with the teacher's actions
and fits again on everything gathered (DAgger: the learner is taught where its own mistakes take it,
not only on the teacher's path). The teacher must
keep the information constraints the policy has (followers never see the goal): its actions are a
function of the same observations, so a policy that fits them is one the paper's network can be.
The result is an ordinary policy checkpoint, for ``--init`` of a PPO stage or for any test.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
import torch.nn.functional as F

from sim.env import LeaderFollowerEnv
from sim.physics import N_ACTIONS
from training.goals import training_scenario
from training.team.policy import PolicyController, TeamPolicy

__all__ = ["CLONE", "ImitationConfig", "imitate", "run_imitation"]

CLONE = ("all", "followers")
"""``ImitationConfig.clone``: which agents' actions the policy is fitted to."""


@dataclass(frozen=True)
class ImitationConfig:
    teacher: str = "centroid_leader"
    """Controller name or checkpoint the policy learns from (``training.controllers.load_controller``)."""
    episodes: int = 2000
    """Teacher episodes of the first round (50 team samples each)."""
    rounds: int = 3
    """DAgger rounds after the first: the learner's own episodes, labelled by the teacher."""
    round_episodes: int = 1000
    epochs: int = 6
    """Passes over everything gathered so far, after each round."""
    batch: int = 1000
    lr: float = 1e-3
    clone: str = "all"
    """Whose actions are fitted: ``all`` agents', or the ``followers``' only (the leader's head keeps its
    initial, near-uniform weights, and the leader learns in the PPO stage that follows)."""
    n_agents: int = 6
    seed: int = 0
    threads: int = 0

    def __post_init__(self) -> None:
        if min(self.episodes, self.epochs, self.batch) < 1 or self.rounds < 0 or self.round_episodes < 1 or self.lr <= 0:
            raise ValueError(f"imitation needs episodes, round_episodes, epochs and batch >= 1, rounds >= 0 and lr > 0; got "
                             f"{self.episodes}, {self.round_episodes}, {self.epochs}, {self.batch}, {self.rounds}, {self.lr}")
        if self.clone not in CLONE:
            raise ValueError(f"clone must be one of {', '.join(CLONE)}, got {self.clone!r}")
        if self.n_agents < 2:
            raise ValueError(f"a team needs a leader and a follower (n_agents >= 2), got {self.n_agents}")


def _gather(teacher, actor, episodes: int, cfg: ImitationConfig, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """States the actor reaches on the training task and the teacher's actions there: ``(E·T, n, 6)``, ``(E·T, n)``."""
    env = LeaderFollowerEnv(training_scenario(cfg.n_agents), episodes)
    obs = env.reset(seed)
    states, labels = [], []
    with torch.no_grad():
        for _ in range(env.config.steps):
            states.append(obs)
            labels.append(teacher.act(obs, env.generator))
            obs = env.step(actor.act(obs, env.generator)).obs
    return torch.cat(states), torch.cat(labels)


def imitate(cfg: ImitationConfig, progress: bool = True, teacher=None) -> tuple[TeamPolicy, dict]:
    """The fitted policy and, per round, the samples, loss and agreement with the teacher on the newest states.
    ``teacher``: the loaded ``cfg.teacher`` when the caller has it already."""
    from tqdm.auto import tqdm

    from training.controllers import load_controller

    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    teacher = teacher if teacher is not None else load_controller(cfg.teacher)
    policy = TeamPolicy()
    optim = torch.optim.Adam(policy.parameters(), lr=cfg.lr)
    first = 1 if cfg.clone == "followers" else 0  # the columns (agents) the loss and the agreement count

    def agreement(s: torch.Tensor, a: torch.Tensor) -> float:
        with torch.no_grad():
            return float((policy(s)[0][:, first:].argmax(-1) == a[:, first:]).float().mean())

    states, labels = _gather(teacher, teacher, cfg.episodes, cfg, cfg.seed)
    rows, start = [], time.perf_counter()
    for r in tqdm(range(cfg.rounds + 1), desc="imitate", unit="round", disable=not progress):
        if r:
            learner = PolicyController(policy, greedy=False)
            new_states, new_labels = _gather(teacher, learner, cfg.round_episodes, cfg, cfg.seed + r)
            policy.train()
            states, labels = torch.cat([states, new_states]), torch.cat([labels, new_labels])
            newest = new_states, new_labels
        else:
            newest = states, labels
        agree = agreement(*newest)  # on the states this round added, before fitting them
        for _ in range(cfg.epochs):
            for idx in torch.randperm(len(states), generator=gen).split(cfg.batch):
                logits, _ = policy(states[idx])
                loss = F.cross_entropy(logits[:, first:].reshape(-1, N_ACTIONS), labels[idx][:, first:].reshape(-1))
                optim.zero_grad(set_to_none=True)
                loss.backward()
                optim.step()
        rows.append({"round": r, "samples": len(states), "loss": float(loss.detach()), "agreement_before_fit": agree,
                     "seconds": round(time.perf_counter() - start, 1)})
    final = agreement(states[-50_000:], labels[-50_000:])
    return policy, {"rounds": rows, "agreement": final, "train_seconds": round(time.perf_counter() - start, 1),
                    "params": policy.num_params()}


def run_imitation(cfg: ImitationConfig, out: str | None, eval_episodes: int = 1000) -> tuple[Path, dict]:
    """Fit, test at n = 6 and zero-shot n = 12 on both goal sets, and save the checkpoint and metrics in a run folder."""
    import json

    from training.checkpoint import save_checkpoint
    from training.controllers import load_controller
    from training.runs import make_run_dir, run_logger, write_config
    from training.team.stage import evaluate_policy

    teacher = load_controller(cfg.teacher)  # an unknown teacher fails before a run folder is made
    run_dir = make_run_dir("goal", "imitation", cfg.seed, out)
    write_config(run_dir, cfg)
    log = run_logger(run_dir)
    log.info("imitating %s: %s", cfg.teacher, cfg)
    policy, metrics = imitate(cfg, teacher=teacher)
    metrics["eval"] = evaluate_policy(PolicyController(policy, name="imitation"), eval_episodes)
    save_checkpoint(run_dir / "checkpoint.pt", kind="policy",
                    config={"algo": "imitation", "policy": policy.config(), "imitation": asdict(cfg)},
                    state_dict=policy.state_dict(), metrics=metrics)
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    log.info("done: %s", json.dumps(metrics))
    return run_dir, metrics
