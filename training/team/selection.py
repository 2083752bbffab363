"""Checkpoint selection: the greedy team validated on episodes of their own over the last part of
training (``PPOConfig.select_*``), and the weights with the best mean success over the goal sets kept."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from training.team.policy import TeamPolicy

PPOConfig = Any
"""A ``training.team.ppo.PPOConfig`` (that module imports this one): its ``n_agents``, ``updates`` and ``select_*``."""

__all__ = ["VALIDATION_SEED", "CHOICE_SEED", "CHOICE_EPISODES", "validate", "success_on", "Selection"]

VALIDATION_SEED = 55_000
"""Seed of the checkpoint-selection episodes (+1 with the goal at the top); no test set uses it."""
CHOICE_SEED = 56_000
"""Seed of the episodes that compare a stage's segments (``training.pipeline.segments``; +1 with the goal
at the top): neither the checkpoint selection that picked each segment's weights nor any test set uses
them, so the comparison is not biased towards the segment whose validations were noisiest."""
CHOICE_EPISODES = 1000
"""Episodes per goal set of that comparison."""


def success_on(policy: TeamPolicy, n_agents: int, episodes: int, seed: int) -> dict[str, float]:
    """Greedy success of ``policy`` on ``episodes`` episodes per goal set (seed ``seed``, +1 at the top)."""
    from sim.rollout import episode_metrics, rollout
    from training.goals import EVAL_GOAL_SETS, eval_scenario
    from training.team.policy import PolicyController

    ctrl = PolicyController(policy)
    out = {gs: episode_metrics(rollout(ctrl, eval_scenario(n_agents, gs), episodes, seed + int(top)))["success_rate"]
           for gs, top in EVAL_GOAL_SETS.items()}
    policy.train()
    return out


def validate(policy: TeamPolicy, cfg: PPOConfig) -> dict[str, float]:
    """Greedy success on ``cfg.select_episodes`` validation episodes per goal set."""
    return success_on(policy, cfg.n_agents, cfg.select_episodes, VALIDATION_SEED)


class Selection:
    """Keeps the weights with the best validation success over the last part of training."""

    def __init__(self, cfg: PPOConfig) -> None:
        self.cfg = cfg
        self.first = int(cfg.select_from * cfg.updates)
        self.rows: list[dict[str, float]] = []
        self.best: tuple[float, int, dict] | None = None

    def due(self, update: int) -> bool:
        last = update == self.cfg.updates - 1
        return self.cfg.select_episodes > 0 and update >= self.first and ((update - self.first) % self.cfg.select_every == 0 or last)

    def __call__(self, update: int, policy: TeamPolicy) -> dict[str, float]:
        success = validate(policy, self.cfg)
        score = sum(success.values()) / len(success)
        self.rows.append({"update": update, **success, "mean": score})
        if self.best is None or score >= self.best[0]:
            self.best = (score, update, {k: v.detach().clone() for k, v in policy.state_dict().items()})
        return {f"select/success_{gs}": v for gs, v in success.items()}

    def finish(self, policy: TeamPolicy) -> dict | None:
        if self.best is None:
            return None
        policy.load_state_dict(self.best[2])
        return {"kept_update": self.best[1], "kept_mean_success": self.best[0], "episodes_per_goal_set": self.cfg.select_episodes,
                "seed": VALIDATION_SEED, "validations": self.rows}
