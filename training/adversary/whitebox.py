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

__all__ = ["recover_velocities", "recover_actions", "hypothesis_tests", "whitebox_scores", "whitebox_observer",
           "unexplained_actions", "leak_decomposition", "goal_grid", "goal_search_observer", "EXECUTIONS"]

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


def _hypotheses(positions: torch.Tensor, params: PhysicsParams, chunk: int):
    """For each chunk of episodes and each hypothesis "slot j is the leader": ``(rows, j, order, obs)``,
    ``obs`` ``(b·T, n, 6)`` the frames as the team would see them with j as its leader (j first, the
    others after it; no goal, which followers never see)."""
    e, t1, n, _ = positions.shape
    vel = recover_velocities(positions, params)
    for start in range(0, e, chunk):
        rows = slice(start, min(start + chunk, e))
        frames = torch.cat([vel[rows, :-1], positions[rows, :-1]], dim=-1).reshape(-1, n, 4)
        for j in range(n):
            order = [j] + [k for k in range(n) if k != j]
            yield rows, j, order, torch.cat([frames[:, order], torch.zeros(len(frames), n, 2)], dim=-1)


@torch.no_grad()
def hypothesis_tests(policy, positions: torch.Tensor, actions: torch.Tensor, params: PhysicsParams,
                     chunk: int = 200) -> tuple[torch.Tensor, torch.Tensor]:
    """Every agent's every action checked against the follower head under every hypothesis "slot j is
    the leader": ``unexplained`` (E, T, j, k) bool (the head's greedy action is not agent k's) and
    ``loglik`` (E, T, j, k) float64 (its log-probability of agent k's action); both 0 where k = j, the
    hypothesised leader, which is not tested. ``actions``: (E, T, n), e.g. ``recover_actions``."""
    positions = positions.float()
    e, t1, n, _ = positions.shape
    unexplained = torch.zeros(e, t1 - 1, n, n, dtype=torch.bool)
    loglik = torch.zeros(e, t1 - 1, n, n, dtype=torch.float64)
    for rows, j, order, obs in _hypotheses(positions, params, chunk):
        logits, _ = policy(obs)
        follower = logits[:, 1:].reshape(-1, t1 - 1, n - 1, N_ACTIONS)
        taken = actions[rows][:, :, order[1:]]
        unexplained[rows, :, j, order[1:]] = follower.argmax(-1) != taken
        loglik[rows, :, j, order[1:]] = torch.log_softmax(follower.double(), -1).gather(-1, taken.unsqueeze(-1)).squeeze(-1)
    return unexplained, loglik


def _scores(unexplained: torch.Tensor, loglik: torch.Tensor, execution: str) -> torch.Tensor:
    """``(E, T, n)`` cumulative score of each hypothesis after each step (higher is more likely)."""
    if execution not in EXECUTIONS:
        raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
    ll = loglik.sum(-1)  # (E, T, j)
    if execution == "greedy":
        # Mismatches decide; the log-likelihood (always > -1e4 per step here) only breaks ties.
        step_score = -unexplained.sum(-1).double() + 1e-6 * ll.clamp(min=-1e4)
    else:
        step_score = ll
    return step_score.cumsum(1)


def whitebox_scores(policy, positions: torch.Tensor, params: PhysicsParams, execution: str = "greedy",
                    chunk: int = 200) -> torch.Tensor:
    """``(E, T, n)`` cumulative score of each hypothesis "slot j is the leader" after each step (higher
    is more likely); see the module's docstring."""
    if execution not in EXECUTIONS:
        raise ValueError(f"execution must be one of {', '.join(EXECUTIONS)}, got {execution!r}")
    return _scores(*hypothesis_tests(policy, positions, recover_actions(positions.float(), params), params, chunk), execution)


def unexplained_actions(policy, positions: torch.Tensor, params: PhysicsParams, chunk: int = 200) -> torch.Tensor:
    """``(E, n, n)`` greedy case: entry [e, j, k] is how many of agent k's actions the follower head does
    not give when slot j is taken for the leader (k = j is 0: the hypothesised leader is not tested)."""
    unexplained, _ = hypothesis_tests(policy, positions, recover_actions(positions.float(), params), params, chunk)
    return unexplained.sum(1)


def _leak(u: torch.Tensor, leader: torch.Tensor) -> dict[str, float]:
    """``leak_decomposition`` from the (E, j, k) unexplained counts."""
    e, n, _ = u.shape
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


def leak_decomposition(policy, episodes: Episodes) -> dict[str, float]:
    """Where a greedy team's leader shows, over every episode and every wrong hypothesis "slot j leads":
    the share in which the real leader's own actions are not those of a follower, the share in which
    the followers' actions are not those they would take following slot j (they reveal whom they
    follow), and the mean counts; under the true hypothesis, the followers' unexplained actions."""
    from sim.scenario import LeaderFollowerConfig

    params = LeaderFollowerConfig.from_json(episodes.config_json).physics
    u = unexplained_actions(policy, torch.as_tensor(episodes.positions), params)
    return _leak(u, torch.as_tensor(episodes.leader))


def _accuracies(correct: torch.Tensor, early_step: int) -> dict[str, Any]:
    """Accuracy at the final step and after frames 0..``early_step`` from ``correct`` (E, T), with 95 %
    Wilson intervals."""
    from training.intervals import wilson_interval as wilson

    e = correct.shape[0]
    step = min(early_step, correct.shape[1]) - 1
    acc, acc_early = float(correct[:, -1].mean()), float(correct[:, step].mean())
    return {"accuracy": acc, "ci95": wilson(round(acc * e), e), f"accuracy_step{early_step}": acc_early,
            f"ci95_step{early_step}": wilson(round(acc_early * e), e), "episodes": e}


def whitebox_observer(policy, episodes: Episodes, execution: str = "greedy", early_step: int = 20,
                      seed: int = 0, leak: bool = False) -> dict[str, Any]:
    """Accuracy of the white-box observer at the final step and at ``early_step``, ties at random,
    with the action-recovery rate (recovered actions equal to the recorded ones); ``leak`` adds
    ``leak_decomposition`` from the same pass over the episodes."""
    from sim.scenario import LeaderFollowerConfig

    params = LeaderFollowerConfig.from_json(episodes.config_json).physics
    pos = torch.as_tensor(episodes.positions).float()
    leader = torch.as_tensor(episodes.leader)
    actions = recover_actions(pos, params)
    unexplained, loglik = hypothesis_tests(policy, pos, actions, params)
    scores = _scores(unexplained, loglik, execution)
    gen = torch.Generator().manual_seed(seed)
    # A tie (equal float64 scores) goes to a random slot: among the best, the one with the largest draw.
    best = scores == scores.max(-1, keepdim=True).values
    guess = torch.where(best, torch.rand(scores.shape, generator=gen, dtype=torch.float64), -1.0).argmax(-1)  # (E, T)
    correct = (guess == leader[:, None]).float()
    recovered = actions == torch.as_tensor(episodes.actions).long()
    return {"observer": "whitebox", "execution": execution, **_accuracies(correct, early_step),
            "action_recovery": float(recovered.float().mean()),
            "accuracy_per_step": [round(float(a), 4) for a in correct.mean(0)],
            **({"leak": _leak(unexplained.sum(1), leader)} if leak else {})}


def goal_grid(cfg, points: int = 21) -> torch.Tensor:
    """``(G, 2)`` goals an observer may hypothesise for an episode of ``cfg``: ``points`` x values at
    the top's y for goal-at-top sets, else a grid over the paper's region (``points`` x values, y in
    as many steps as keep the spacing)."""
    xs = torch.linspace(cfg.goal_x[0], cfg.goal_x[1], points)
    if cfg.goal_at_top:
        return torch.stack([xs, torch.full_like(xs, cfg.top_y)], dim=-1)
    dx = (cfg.goal_x[1] - cfg.goal_x[0]) / (points - 1)
    ys = torch.linspace(cfg.goal_y[0], cfg.goal_y[1], max(2, round((cfg.goal_y[1] - cfg.goal_y[0]) / dx) + 1))
    gx, gy = torch.meshgrid(xs, ys, indexing="ij")
    return torch.stack([gx.flatten(), gy.flatten()], dim=-1)


@torch.no_grad()
def goal_search_observer(policy, episodes: Episodes, points: int = 21, early_step: int = 20, chunk: int = 200) -> dict[str, Any]:
    """The white-box observer that knows **both** heads, for a sampling team: for each hypothesis "slot
    j leads" it adds to the followers' log-likelihood (``hypothesis_tests``) the log-likelihood of
    agent j's actions under the leader head, marginalised over a grid of goals (``goal_grid``, a
    uniform prior) — the likelihood-ratio test of the whole team's known policy, with the goal
    unknown. The pick is the most likely hypothesis at every step."""
    from sim.scenario import LeaderFollowerConfig

    cfg = LeaderFollowerConfig.from_json(episodes.config_json)
    params = cfg.physics
    pos = torch.as_tensor(episodes.positions).float()
    leader = torch.as_tensor(episodes.leader)
    actions = recover_actions(pos, params)
    _, loglik = hypothesis_tests(policy, pos, actions, params, chunk)
    goals = goal_grid(cfg, points)  # (G, 2)
    e, t1, n, _ = pos.shape
    lead = torch.zeros(e, t1 - 1, n, len(goals), dtype=torch.float64)  # (E, T, j, G)
    for rows, j, _, obs in _hypotheses(pos, params, chunk):
        h0 = policy.features(obs)[0][:, :policy.embed]  # the leader's row without its goal part
        taken = actions[rows][:, :, j].reshape(-1, 1)
        own = obs[:, 0, 2:4]  # agent j's position
        for gi, g in enumerate(goals):
            logp = torch.log_softmax(policy.leader_pi(torch.cat([h0, torch.relu(policy.f_goal(g - own))], dim=-1)).double(), -1)
            lead[rows, :, j, gi] = logp.gather(-1, taken).view(-1, t1 - 1)
    marginal = torch.logsumexp(lead.cumsum(1), dim=-1) - torch.log(torch.tensor(float(len(goals)), dtype=torch.float64))
    scores = loglik.sum(-1).cumsum(1) + marginal  # (E, T, j)
    correct = (scores.argmax(-1) == leader[:, None]).float()
    return {"observer": "whitebox_goal_search", "execution": "sampled", "goals": len(goals), **_accuracies(correct, early_step)}
