"""The white-box observer: it knows the team's follower policy and asks which agent did not follow it.

A learned team's followers run one policy head on what they observe: their own and the others'
velocities and positions and which agent is the leader — never the goal. An observer who has that
head (the fresh observers of ``leaderid observe`` can only learn to approximate it from episodes)
tests every hypothesis "slot j is the leader": under it, every other agent must have taken the action
the follower head gives for its observation. Only the true hypothesis explains the followers; a
false one treats the real leader as a follower (and it is not one: it alone steers to the goal) and
hands the followers a wrong leader to follow.

Positions only: velocities are the positions' differences over dt (the integrator moves a position
by its new velocity), and each agent's action is the one whose one-step simulation from the recorded
state lands nearest its recorded next position (``recover_actions``; forces on an agent depend on the
positions and its own action only).

Scores, per hypothesis and step, summed over the frames seen so far:

- ``greedy`` (the team acts greedily, as every evaluation here): the number of follower actions the
  hypothesis does not explain, ties broken by the log-likelihood below;
- ``sampled`` (the team samples its actions): the log-likelihood of the other agents' actions under
  the follower head — the likelihood-ratio test of a known follower policy. It leaves out the
  leader's own actions, which depend on the goal the observer does not know, so it is a lower bound
  on what an ideal observer can do.

The pick is the best-scoring hypothesis. Only teams of ``training.team.policy.TeamPolicy`` (Naive
MARL, Ours, Co-trained, Robust) have such a head.
"""

from __future__ import annotations

from typing import Any

import torch

from sim.episodes import Episodes
from sim.physics import N_ACTIONS, PhysicsParams, step

__all__ = ["recover_velocities", "recover_actions", "whitebox_scores", "whitebox_observer", "unexplained_actions",
           "leak_decomposition", "EXECUTIONS"]

EXECUTIONS = ("greedy", "sampled")


def recover_velocities(positions: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """``(E, T+1, n, 2)`` velocities from positions: 0 at the start, then (x_{t+1} − x_t) / dt."""
    vel = torch.zeros_like(positions)
    vel[:, 1:] = (positions[:, 1:] - positions[:, :-1]) / params.dt
    return vel


def recover_actions(positions: torch.Tensor, params: PhysicsParams) -> torch.Tensor:
    """``(E, T, n)`` actions from positions: for each agent and step, the action whose one-step
    simulation from the recorded state comes nearest its recorded next position."""
    vel = recover_velocities(positions, params)
    e, t1, n, _ = positions.shape
    pos_t = positions[:, :-1].reshape(-1, n, 2)
    vel_t = vel[:, :-1].reshape(-1, n, 2)
    target = positions[:, 1:].reshape(-1, n, 2)
    errors = []
    for a in range(N_ACTIONS):  # every agent takes action a; an agent's own update ignores the others' actions
        nxt, _ = step(pos_t, vel_t, torch.full(pos_t.shape[:2], a, dtype=torch.long), params)
        errors.append((nxt - target).norm(dim=-1))
    return torch.stack(errors, dim=-1).argmin(-1).view(e, t1 - 1, n)


@torch.no_grad()
def whitebox_scores(policy, positions: torch.Tensor, params: PhysicsParams, execution: str = "greedy",
                    chunk: int = 200) -> torch.Tensor:
    """``(E, T, n)`` cumulative score of each hypothesis "slot j is the leader" after each step (higher
    is more likely); see the module's docstring."""
    if execution not in EXECUTIONS:
        raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
    positions = positions.float()
    e, t1, n, _ = positions.shape
    out = torch.empty(e, t1 - 1, n, dtype=torch.float64)
    for start in range(0, e, chunk):
        pos = positions[start:start + chunk]
        b = pos.shape[0]
        vel = recover_velocities(pos, params)
        acts = recover_actions(pos, params)  # (b, T, n)
        frames = torch.cat([vel[:, :-1], pos[:, :-1]], dim=-1).reshape(b * (t1 - 1), n, 4)
        for j in range(n):
            order = [j] + [k for k in range(n) if k != j]  # the hypothesised leader first, as the team sees it
            obs = torch.cat([frames[:, order], torch.zeros(b * (t1 - 1), n, 2)], dim=-1)  # no goal: followers never see it
            logits, _ = policy(obs)
            follower = logits[:, 1:].reshape(b, t1 - 1, n - 1, N_ACTIONS)
            taken = acts[:, :, order[1:]]
            loglik = torch.log_softmax(follower.double(), -1).gather(-1, taken.unsqueeze(-1)).squeeze(-1).sum(-1)  # (b, T)
            if execution == "greedy":
                unexplained = (follower.argmax(-1) != taken).sum(-1).double()
                # Mismatches decide; the log-likelihood (always > -1e4 per step here) only breaks ties.
                score = -unexplained + 1e-6 * loglik.clamp(min=-1e4)
            else:
                score = loglik
            out[start:start + b, :, j] = score.cumsum(1)
    return out


@torch.no_grad()
def unexplained_actions(policy, positions: torch.Tensor, params: PhysicsParams, chunk: int = 200) -> torch.Tensor:
    """``(E, n, n)`` greedy case: entry [e, j, k] is how many of agent k's actions the follower head does
    not give when slot j is taken for the leader (k = j is 0: the hypothesised leader is not tested)."""
    positions = positions.float()
    e, t1, n, _ = positions.shape
    out = torch.zeros(e, n, n, dtype=torch.long)
    for start in range(0, e, chunk):
        pos = positions[start:start + chunk]
        b = pos.shape[0]
        vel = recover_velocities(pos, params)
        acts = recover_actions(pos, params)
        frames = torch.cat([vel[:, :-1], pos[:, :-1]], dim=-1).reshape(b * (t1 - 1), n, 4)
        for j in range(n):
            order = [j] + [k for k in range(n) if k != j]
            logits, _ = policy(torch.cat([frames[:, order], torch.zeros(b * (t1 - 1), n, 2)], dim=-1))
            follower = logits[:, 1:].reshape(b, t1 - 1, n - 1, N_ACTIONS)
            out[start:start + b, j, order[1:]] = (follower.argmax(-1) != acts[:, :, order[1:]]).sum(1)
    return out


def leak_decomposition(policy, episodes: Episodes) -> dict[str, float]:
    """Where a greedy team's leader shows, over every episode and every wrong hypothesis "slot j leads":
    the share in which the real leader's own actions are not those of a follower, the share in which
    the followers' actions are not those they would take following slot j (they reveal whom they
    follow), and the mean counts; under the true hypothesis, the followers' unexplained actions."""
    from sim.scenario import LeaderFollowerConfig

    params = LeaderFollowerConfig.from_json(episodes.config_json).physics
    u = unexplained_actions(policy, torch.as_tensor(episodes.positions), params)  # (E, j, k)
    e, n, _ = u.shape
    leader = torch.as_tensor(episodes.leader)
    eye = torch.eye(n, dtype=torch.bool)
    is_leader = torch.nn.functional.one_hot(leader, n).bool()  # (E, k)
    wrong = ~is_leader  # hypotheses j != the leader
    own = u.gather(2, leader.view(e, 1, 1).expand(e, n, 1)).squeeze(-1)  # (E, j): the real leader's count
    others = (u * (~is_leader[:, None, :] & ~eye[None]).long()).sum(-1)  # (E, j): followers other than j
    true_h = u[torch.arange(e), leader]  # (E, k) under the true hypothesis
    return {"wrong_hypotheses": int(wrong.sum()),
            "leader_unexplained_share": float((own[wrong] > 0).float().mean()),
            "followers_unexplained_share": float((others[wrong] > 0).float().mean()),
            "leader_unexplained_mean": float(own[wrong].float().mean()),
            "followers_unexplained_mean": float(others[wrong].float().mean()),
            "true_hypothesis_unexplained_mean": float(true_h.sum(-1).float().mean())}


def whitebox_observer(policy, episodes: Episodes, execution: str = "greedy", early_step: int = 20,
                      seed: int = 0) -> dict[str, Any]:
    """Accuracy of the white-box observer at the final step and at ``early_step``, ties at random,
    with the action-recovery rate (recovered actions equal to the recorded ones)."""
    from sim.scenario import LeaderFollowerConfig
    from training.intervals import wilson_interval as wilson

    params = LeaderFollowerConfig.from_json(episodes.config_json).physics
    pos = torch.as_tensor(episodes.positions)
    leader = torch.as_tensor(episodes.leader)
    scores = whitebox_scores(policy, pos, params, execution)
    gen = torch.Generator().manual_seed(seed)
    # A tie (equal float64 scores) goes to a random slot: among the best, the one with the largest draw.
    best = scores == scores.max(-1, keepdim=True).values
    guess = torch.where(best, torch.rand(scores.shape, generator=gen, dtype=torch.float64), -1.0).argmax(-1)  # (E, T)
    correct = (guess == leader[:, None]).float()
    recovered = recover_actions(pos, params) == torch.as_tensor(episodes.actions).long()
    e = len(leader)
    step = min(early_step, correct.shape[1]) - 1  # the pick after frames 0..early_step
    acc, acc_early = float(correct[:, -1].mean()), float(correct[:, step].mean())
    return {"observer": "whitebox", "execution": execution, "accuracy": acc, "ci95": wilson(round(acc * e), e),
            f"accuracy_step{early_step}": acc_early, f"ci95_step{early_step}": wilson(round(acc_early * e), e),
            "episodes": e, "action_recovery": float(recovered.float().mean()),
            "accuracy_per_step": [round(float(a), 4) for a in correct.mean(0)]}
