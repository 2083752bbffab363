"""PPO for the team policy on the batched simulator (stage 1, and stage 3 through the reward hook).

Reads top to bottom: arguments, derived sizes, seeding, rollout of every parallel environment for
one whole 50-step episode, extra per-step team rewards from the finished rollout (the hook), GAE
with the value bootstrapped at the time limit, clipped PPO updates over whole-team minibatches,
logging. All episodes of a rollout start and end together, so no episode crosses an update.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from tqdm.auto import tqdm

from sim.env import LeaderFollowerEnv
from sim.physics import N_ACTIONS
from sim.scenario import LeaderFollowerConfig
from training.goals import TRAIN_TOP_GOAL_SHARE
from training.team.policy import TeamPolicy
from training.team.selection import Selection

__all__ = ["PPOConfig", "Rollout", "compute_gae", "train_ppo", "ppo_scenario", "PPOResult"]


@dataclass
class PPOConfig:
    frames: int = 2_000_000
    """Environment frames (env steps summed over parallel environments) to train for."""
    n_envs: int = 400
    """Parallel environments; each runs one whole episode per update."""
    n_agents: int = 6
    """Team size during training (leader included)."""
    team_sizes: list[int] | None = None
    """Team sizes cycled over the updates (each update's rollout is one size, the frames the same);
    None: ``n_agents`` only. Every size must be at least 2."""
    top_goal_share: float = TRAIN_TOP_GOAL_SHARE
    """Share of training episodes with the goal at the top (the study's goals); the rest are drawn from
    the paper's region. The default is every method's training distribution (``training.goals``)."""
    success_bonus: float = 50.0
    """Reward to every agent on each step at which the bonus test passes (the reference's +50)."""
    bonus_test: str = "team"
    """When the +50 bonus fires (``LeaderFollowerConfig.bonus_test``): the success test (``team``) or
    the reference's every-agent-within-0.12 (``strict``)."""
    bonus_centroid_radius: float | None = None
    """Training only: the centroid radius of the bonus test (None: the success test's, 0.15). Smaller asks
    the team to put its centroid, not only its leader, on the goal; validation and tests keep the success test."""
    seed: int = 0
    """Seed of torch, the environments and the sampling."""
    lr: float = 1e-3
    """Adam learning rate (the reference's value)."""
    anneal_lr: bool = True
    """Decay the learning rate linearly to 0 over training."""
    epochs: int = 4
    """Passes over each rollout."""
    minibatch_teams: int = 2000
    """Team samples (one env at one time step, all its agents together) per minibatch."""
    gamma: float = 0.99
    """Discount."""
    gae_lambda: float = 0.95
    """GAE λ."""
    clip: float = 0.2
    """PPO ratio clip, also used for the clipped value loss."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Gradient-norm clip."""
    norm_adv: bool = True
    """Normalise advantages per minibatch (the reference did not; it speeds up large-batch training)."""
    reward_scale: float = 0.01
    """Multiply rewards by this before GAE (values stay O(1)); does not change the optimal policy."""
    threads: int = 0
    """torch threads (0: leave torch's default)."""
    bf16: bool = False
    """Run the network under bfloat16 autocast (opt-in: results then depend on the CPU's bf16 units)."""
    log_every: int = 1
    """Log scalars every this many updates."""
    followers_know_leader: bool = True
    """The paper's policy (True), or the blind-follower variant whose followers are not told who leads
    (``TeamPolicy(followers_know_leader=False)``); used when training starts from fresh weights."""
    mimic_coef: float = 0.0
    """Weight of KL(leader's policy ‖ the follower head's at the leader's place) in the loss: the leader
    learns to act as a follower would in its place, which is the evidence the white-box observer
    weighs (``training/adversary/whitebox.py``). Needs ``followers_know_leader=False``: the paper's
    follower head reads the leader's embedding, so "a follower in the leader's place" is not defined."""
    team_progress: float = 0.0
    """Share of each agent's progress reward replaced by the team's mean progress (0: each its own, the
    paper's; 1: every agent the team's mean); the bonus is the team's already. Off by default (the README's trial)."""
    value_warmup: int = 0
    """Updates at the start that train only the value heads (the policy stays as it is): for a start
    from weights whose critic has not learned this reward (e.g. imitated ones), whose first advantages are noise."""
    select_episodes: int = 500
    """Checkpoint selection: greedy validation episodes per goal set (n = ``n_agents``, seeds of their
    own, never the test episodes'); 0 keeps the last update's weights."""
    select_every: int = 4
    """... validated every this many updates ..."""
    select_from: float = 0.6
    """... over the last part of training, from this share of the updates on; the weights with the
    highest mean validation success over the two goal sets are kept (ties: the later)."""

    def __post_init__(self) -> None:
        if self.mimic_coef < 0 or (self.mimic_coef > 0 and self.followers_know_leader):
            raise ValueError(f"mimic_coef must be >= 0, and > 0 only with blind followers (followers_know_leader=False, "
                             f"--blind-followers); got {self.mimic_coef} with followers_know_leader={self.followers_know_leader}")
        if not 0.0 <= self.team_progress <= 1.0:
            raise ValueError(f"team_progress must be in [0, 1] (the share of the team's mean progress), got {self.team_progress}")
        if self.bonus_centroid_radius is not None and self.bonus_centroid_radius <= 0:
            raise ValueError(f"bonus_centroid_radius must be > 0 (or None: the success test's), got {self.bonus_centroid_radius}")
        if self.value_warmup < 0:
            raise ValueError(f"value_warmup counts updates (>= 0), got {self.value_warmup}")
        if self.epochs < 1:
            raise ValueError(f"PPO needs at least one pass over each rollout (epochs >= 1), got {self.epochs}")
        if self.select_every < 1 or not 0.0 <= self.select_from <= 1.0 or self.select_episodes < 0:
            raise ValueError(f"checkpoint selection needs select_every >= 1, select_from in [0, 1] and select_episodes >= 0 "
                             f"(0: off); got {self.select_every}, {self.select_from}, {self.select_episodes}")

    def sizes(self) -> list[int]:
        """The team sizes training cycles over (``team_sizes``, or ``[n_agents]``)."""
        sizes = [int(n) for n in self.team_sizes] if self.team_sizes else [self.n_agents]
        if min(sizes) < 2:
            raise ValueError(f"team sizes must be at least 2 (a leader and a follower), got {sizes}")
        return sizes

    @property
    def steps(self) -> int:
        return LeaderFollowerConfig().steps

    @property
    def frames_per_update(self) -> int:
        return self.n_envs * self.steps

    @property
    def updates(self) -> int:
        return max(1, self.frames // self.frames_per_update)


@dataclass
class Rollout:
    """One finished batch of episodes, internal order (leader = agent 0)."""

    obs: torch.Tensor  # (T, B, n, 6) observation before each step
    last_obs: torch.Tensor  # (B, n, 6) after the last step (for the time-limit bootstrap)
    actions: torch.Tensor  # (T, B, n)
    logp: torch.Tensor  # (T, B, n)
    values: torch.Tensor  # (T + 1, B, n); the last row is V(s_T)
    rewards: torch.Tensor  # (T, B, n) task rewards
    positions: torch.Tensor  # (T + 1, B, n, 2)
    display_order: torch.Tensor  # (B, n): slot j shows internal agent display_order[:, j]
    success: torch.Tensor  # (B,) team success at the last step


ExtraReward = Callable[[Rollout], torch.Tensor]
"""Hook: a finished rollout → extra per-step team reward (T, B), added to every agent's reward."""


def mix_team_progress(rewards: torch.Tensor, share: float) -> torch.Tensor:
    """Each agent's reward ``(..., n)`` moved ``share`` of the way to the team's mean; the bonus, equal
    across agents, stays; the team's sum stays."""
    return rewards + share * (rewards.mean(-1, keepdim=True) - rewards) if share else rewards


def compute_gae(rewards: torch.Tensor, values: torch.Tensor, gamma: float, lam: float,
                bootstrap: bool = True) -> tuple[torch.Tensor, torch.Tensor]:
    """Advantages and returns for episodes that all end after ``T = rewards.shape[0]`` steps.

    ``values`` has T + 1 rows. With ``bootstrap`` the episode end is a time limit, so the value of
    the state after the last step stands in for the rest of the episode; without it that state
    is terminal (value 0).
    """
    t_len = rewards.shape[0]
    next_value = values[t_len] if bootstrap else torch.zeros_like(values[t_len])
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    for t in reversed(range(t_len)):
        delta = rewards[t] + gamma * next_value - values[t]
        last = delta + gamma * lam * last
        adv[t] = last
        next_value = values[t]
    return adv, adv + values[:t_len]


def cpu_has_fast_bf16() -> bool:
    """Native bf16 matrix units (AMX or AVX512-BF16): autocast roughly halves the network's time there."""
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return False
    return "amx_bf16" in flags or "avx512_bf16" in flags


def _autocast(enabled: bool):
    return torch.autocast("cpu", dtype=torch.bfloat16, enabled=enabled)


def _evaluate(policy: TeamPolicy, obs: torch.Tensor, bf16: bool, mimic: bool = False) -> tuple[torch.Tensor, ...]:
    """Logits and values in fp32; with ``mimic`` also ``TeamPolicy.forward_mimic``'s third output."""
    with _autocast(bf16):
        out = policy.forward_mimic(obs) if mimic else policy(obs)
    return tuple(t.float() for t in out)


@torch.no_grad()
def collect(policy: TeamPolicy, env: LeaderFollowerEnv, gen: torch.Generator, bf16: bool = False) -> Rollout:
    obs = env.reset(generator=gen)
    steps = env.config.steps
    obs_buf, act_buf, logp_buf, val_buf, rew_buf, pos_buf = [], [], [], [], [], [env.pos]
    for _ in range(steps):
        logits, value = _evaluate(policy, obs, bf16)
        logp_all = torch.log_softmax(logits, dim=-1)
        action = torch.multinomial(logp_all.exp().reshape(-1, N_ACTIONS), 1, generator=gen).view(logits.shape[:2])
        obs_buf.append(obs)
        act_buf.append(action)
        logp_buf.append(logp_all.gather(-1, action.unsqueeze(-1)).squeeze(-1))
        val_buf.append(value)
        result = env.step(action)
        rew_buf.append(result.reward)
        pos_buf.append(env.pos)
        obs = result.obs
    _, last_value = _evaluate(policy, obs, bf16)
    val_buf.append(last_value)
    return Rollout(torch.stack(obs_buf), obs, torch.stack(act_buf), torch.stack(logp_buf), torch.stack(val_buf),
                   torch.stack(rew_buf), torch.stack(pos_buf), env.display_order, result.success)


@dataclass
class PPOResult:
    policy: TeamPolicy
    history: list[dict[str, float]]
    seconds: float
    rollout_frames_per_s: float
    update_frames_per_s: float
    selection: dict | None = None
    """Checkpoint selection: the kept update and every validation (None when it is off)."""


def ppo_scenario(cfg: PPOConfig, n_agents: int) -> LeaderFollowerConfig:
    """The task the team trains on at one team size: the training goal distribution and the bonus test
    (with ``bonus_centroid_radius``, a tighter centroid than the success test's); never the tests' task."""
    bonus = {} if cfg.bonus_centroid_radius is None else {"centroid_radius": cfg.bonus_centroid_radius}
    return LeaderFollowerConfig(n_agents=n_agents, top_goal_share=cfg.top_goal_share, bonus_test=cfg.bonus_test,
                                success_bonus=cfg.success_bonus, **bonus)


def train_ppo(cfg: PPOConfig, *, extra_reward: ExtraReward | None = None, logger=None,
              policy: TeamPolicy | None = None, progress: bool = True, desc: str = "ppo",
              on_update: Callable[[int, Rollout], dict[str, float] | None] | None = None) -> PPOResult:
    """Train a team policy; ``extra_reward`` adds per-step team rewards computed from each rollout."""
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    bf16 = bool(cfg.bf16)
    torch.manual_seed(cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    sizes = cfg.sizes()
    envs = {n: LeaderFollowerEnv(ppo_scenario(cfg, n), cfg.n_envs) for n in dict.fromkeys(sizes)}
    policy = policy if policy is not None else TeamPolicy(followers_know_leader=cfg.followers_know_leader)
    if policy.followers_know_leader != cfg.followers_know_leader:
        raise ValueError(f"the starting policy's followers_know_leader is {policy.followers_know_leader}, the training "
                         f"config's {cfg.followers_know_leader}: give both the same (--blind-followers)")
    optim = torch.optim.Adam(policy.parameters(), lr=cfg.lr, eps=1e-5)
    all_params, value_params, not_value = list(policy.parameters()), [], []
    for name, q in policy.named_parameters():
        (value_params if name.startswith(("leader_v.", "follower_v.")) else not_value).append(q)
    t_len, b = cfg.steps, cfg.n_envs
    team_samples = t_len * b
    history: list[dict[str, float]] = []
    selection = Selection(cfg)
    t_rollout = t_update = 0.0
    start = time.perf_counter()
    bar = tqdm(range(cfg.updates), desc=desc, unit="update", disable=not progress, dynamic_ncols=True)
    for update in bar:
        if cfg.anneal_lr:
            optim.param_groups[0]["lr"] = cfg.lr * (1.0 - update / cfg.updates)
        t0 = time.perf_counter()
        n = sizes[update % len(sizes)]
        ro = collect(policy, envs[n], gen, bf16)
        rewards = mix_team_progress(ro.rewards, cfg.team_progress)
        extra_mean = 0.0
        if extra_reward is not None:
            extra = extra_reward(ro)  # (T, B), the same for every agent
            extra_mean = float(extra.sum(0).mean())
            rewards = rewards + extra.unsqueeze(-1)
        # Values are learned on the scaled reward; the time limit is not a terminal state.
        adv, ret = compute_gae(rewards * cfg.reward_scale, ro.values, cfg.gamma, cfg.gae_lambda, bootstrap=True)
        t1 = time.perf_counter()

        b_obs = ro.obs.reshape(team_samples, n, -1)
        b_act = ro.actions.reshape(team_samples, n)
        b_logp = ro.logp.reshape(team_samples, n)
        b_adv = adv.reshape(team_samples, n)
        b_ret = ret.reshape(team_samples, n)
        b_val = ro.values[:-1].reshape(team_samples, n)
        stats = {"losses/policy": 0.0, "losses/value": 0.0, "losses/entropy": 0.0, "losses/approx_kl": 0.0,
                 "losses/clip_frac": 0.0, **({"losses/mimic_kl": 0.0} if cfg.mimic_coef > 0 else {})}
        count = 0
        for _ in range(cfg.epochs):
            perm = torch.randperm(team_samples, generator=gen)
            for mb in perm.split(cfg.minibatch_teams):  # whole teams: one env at one step, all agents
                logits, value, *mimic = _evaluate(policy, b_obs[mb], bf16, mimic=cfg.mimic_coef > 0)
                logp_all = torch.log_softmax(logits, dim=-1)
                logp = logp_all.gather(-1, b_act[mb].unsqueeze(-1)).squeeze(-1)
                entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
                mb_adv = b_adv[mb]
                if cfg.norm_adv:
                    mb_adv = (mb_adv - mb_adv.mean()) / (mb_adv.std() + 1e-8)
                log_ratio = logp - b_logp[mb]
                ratio = log_ratio.exp()
                pg_loss = torch.max(-mb_adv * ratio, -mb_adv * ratio.clamp(1 - cfg.clip, 1 + cfg.clip)).mean()
                v_clipped = b_val[mb] + (value - b_val[mb]).clamp(-cfg.clip, cfg.clip)
                v_loss = 0.5 * torch.max((value - b_ret[mb]) ** 2, (v_clipped - b_ret[mb]) ** 2).mean()
                warm = update < cfg.value_warmup
                loss = cfg.vf_coef * v_loss if warm else pg_loss + cfg.vf_coef * v_loss - cfg.ent_coef * entropy
                if cfg.mimic_coef > 0:  # the leader's distance from a follower in its place, both heads learn
                    lead = logp_all[:, 0]
                    mimic_kl = (lead.exp() * (lead - torch.log_softmax(mimic[0], dim=-1))).sum(-1).mean()
                    loss = loss + cfg.mimic_coef * mimic_kl
                optim.zero_grad(set_to_none=True)
                loss.backward()
                if warm:  # the shared layers carry the policy too: only the value heads move
                    for param in not_value:
                        param.grad = None
                nn.utils.clip_grad_norm_(value_params if warm else all_params, cfg.max_grad_norm)
                optim.step()
                with torch.no_grad():
                    stats["losses/policy"] += float(pg_loss)
                    stats["losses/value"] += float(v_loss)
                    stats["losses/entropy"] += float(entropy)
                    stats["losses/approx_kl"] += float(((ratio - 1) - log_ratio).mean())
                    stats["losses/clip_frac"] += float(((ratio - 1).abs() > cfg.clip).float().mean())
                    if cfg.mimic_coef > 0:
                        stats["losses/mimic_kl"] += float(mimic_kl)
                count += 1
        t2 = time.perf_counter()
        t_rollout += t1 - t0
        t_update += t2 - t1
        hook_stats = on_update(update, ro) if on_update is not None else None
        frames = (update + 1) * cfg.frames_per_update
        success = float(ro.success.float().mean())
        row = {k: v / count for k, v in stats.items()}
        if isinstance(hook_stats, dict):  # e.g. the robust stage's observers: logged with the rest
            row.update(hook_stats)
        if selection.due(update):
            row.update(selection(update, policy))
        row.update({
            "charts/success_rate": success,
            "charts/task_return": float(ro.rewards.sum(0).mean()),
            "charts/extra_return": extra_mean,
            "charts/lr": optim.param_groups[0]["lr"],
            "perf/frames_per_s": frames / (time.perf_counter() - start),
            "perf/rollout_frames_per_s": frames / t_rollout,
            "perf/update_frames_per_s": frames / t_update,
        })
        history.append({"frames": frames, **row})
        if logger is not None and update % cfg.log_every == 0:
            logger.log(frames, row)
        bar.set_postfix(fps=f"{row['perf/frames_per_s']:,.0f}", success=f"{success:.2f}",
                        ret=f"{row['charts/task_return']:.0f}")
    bar.close()
    kept = selection.finish(policy)
    total = time.perf_counter() - start
    frames = cfg.updates * cfg.frames_per_update
    return PPOResult(policy, history, total, frames / max(t_rollout, 1e-9), frames / max(t_update, 1e-9), kept)


def save_policy(path: Path, policy: TeamPolicy, cfg: PPOConfig, algo: str, metrics: dict) -> Path:
    from training.checkpoint import save_checkpoint

    return save_checkpoint(path, kind="policy", config={"algo": algo, "policy": policy.config(), "ppo": asdict(cfg)},
                           state_dict=policy.state_dict(), metrics=metrics)
