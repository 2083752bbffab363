"""Zheng et al.'s private-flocking controller: Reynolds flocking tuned by 13 genes.

Followers do not know who leads: each one steers by separation, alignment and cohesion over the
agents within a radius, the leader being just another neighbour. The leader heads for the goal at
speed ``v_leader`` (slowing down as it arrives) and adds its own weighted flocking terms.

Every rule yields a *desired velocity*; the action is the one of the 5 discrete actions whose
predicted next velocity (the physics' damping and acceleration, contacts ignored) is closest to it,
kept at no-op unless it cuts the velocity error by more than ``DEADBAND`` (which stops agents from
shoving each other endlessly inside a tight group).

The controller is batched over environments *and* over a population of genomes: with genes of
shape ``(P, 13)`` and observations of ``P·B`` environments, environment ``e`` uses genome
``e // B``. Nothing loops in Python over agents, environments or genomes.

Rules for agent i over its neighbours j ≠ i at distance d_ij (each zero when no neighbour is in range):

- separation  S_i = K · Σ_{d_ij < r_sep} (r_sep − d_ij) · (p_i − p_j) / d_ij
- alignment   A_i = mean_{d_ij < r_ali} v_j
- cohesion    C_i = K · (mean_{d_ij < r_coh} p_j − p_i)
- goal        G   = unit(goal − p_0) · min(v_leader, K_ARRIVE · |goal − p_0|)   (leader only)

follower:  v* = w_sep·S + w_ali·A + w_coh·C
leader:    v* = (1 − w_ali_L)·G + w_ali_L·A + w_sep_L·S + w_coh_L·C
(the leader's alignment weight, in [0, 1], blends its goal velocity with its neighbours').
K = POSITION_GAIN, K_ARRIVE = ARRIVAL_GAIN and DEADBAND are fixed constants of the controller, not genes;
they were chosen by an evolution-strategy search over them together with the genes and are saved in
every genome file.

Genomes outside the bounds of :data:`GENE_BOUNDS` (the facts file's) are **refused** with a
ValueError naming the gene; :func:`clip_genes` is there for callers that want clipping (the GA
clips its children into its own search box, which lies inside these bounds).

In the seed authors' adaptation the code that set the genes wrote attribute names the controller
never read, so only 3 of the 13 genes took effect. Here every gene is read by ``desired_velocity``
and tests/training/test_zheng.py checks that perturbing any one of them changes the actions.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import torch

from sim.physics import ACTION_VECTORS, PhysicsParams

__all__ = ["GENE_NAMES", "GENE_BOUNDS", "N_GENES", "POSITION_GAIN", "ARRIVAL_GAIN", "DEADBAND", "ZhengFlocking",
           "check_genes", "clip_genes", "genes_to_dict", "genes_from_dict", "load_genome_controller",
           "save_genome", "GENOME_FORMAT"]

GENE_NAMES: tuple[str, ...] = (
    "v_leader",
    "leader_w_sep", "leader_w_ali", "leader_w_coh",
    "leader_r_sep", "leader_r_ali", "leader_r_coh",
    "follower_w_sep", "follower_w_ali", "follower_w_coh",
    "follower_r_sep", "follower_r_ali", "follower_r_coh",
)
N_GENES = len(GENE_NAMES)

#: Bounds of every gene, from the seed authors' adaptation (see the facts file).
GENE_BOUNDS: tuple[tuple[float, float], ...] = (
    (0.5, 1.5),
    (0.0, 1.0), (0.0, 1.0), (0.0, 2.0),
    (0.1, 2.0), (0.1, 2.0), (0.1, 2.0),
    (0.5, 1.5), (0.5, 1.5), (0.5, 1.5),
    (0.1, 2.0), (0.1, 2.0), (0.1, 2.0),
)

POSITION_GAIN = 3.0
"""K (1/s): a position error of 1 asks for a speed of K in the separation and cohesion rules."""
ARRIVAL_GAIN = 10.0
"""K_ARRIVE (1/s): the leader's goal speed shrinks linearly inside v_leader / K_ARRIVE of the goal."""
DEADBAND = 0.07
"""Speed units: an agent thrusts only when that brings its velocity error down by more than this."""

GENOME_FORMAT = "leaderid-zheng-genome"

_V_LEADER, _L_WS, _L_WA, _L_WC, _L_RS, _L_RA, _L_RC, _F_WS, _F_WA, _F_WC, _F_RS, _F_RA, _F_RC = range(N_GENES)


def _bounds_tensor(like: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    b = torch.tensor(GENE_BOUNDS, dtype=like.dtype, device=like.device)
    return b[:, 0], b[:, 1]


def check_genes(genes: torch.Tensor | list | tuple) -> torch.Tensor:
    """Genes as a float tensor ``(P, 13)`` (a single genome ``(13,)`` becomes ``(1, 13)``).

    Raises ValueError for a wrong shape, a non-finite value or a gene outside its bounds.
    """
    g = torch.as_tensor(genes, dtype=torch.float64 if not isinstance(genes, torch.Tensor) else None)
    if not g.dtype.is_floating_point:
        g = g.double()
    if g.dim() == 1:
        g = g.unsqueeze(0)
    if g.dim() != 2 or g.shape[1] != N_GENES:
        raise ValueError(f"genes must have shape (P, {N_GENES}) or ({N_GENES},) in the order {', '.join(GENE_NAMES)}; "
                         f"got {tuple(g.shape)}")
    if not bool(torch.isfinite(g).all()):
        raise ValueError("genes must be finite numbers (got NaN or inf)")
    low, high = _bounds_tensor(g)
    bad = (g < low) | (g > high)
    if bool(bad.any()):
        p, k = (int(i) for i in bad.nonzero()[0])
        raise ValueError(f"gene {GENE_NAMES[k]} of genome {p} is {g[p, k].item():.6g}, outside its bounds "
                         f"[{GENE_BOUNDS[k][0]}, {GENE_BOUNDS[k][1]}]; use training.zheng.flocking.clip_genes to clip")
    return g


def clip_genes(genes: torch.Tensor) -> torch.Tensor:
    """Genes clipped into :data:`GENE_BOUNDS` (any leading shape, last dimension 13)."""
    low, high = _bounds_tensor(genes)
    return torch.maximum(torch.minimum(genes, high), low)


def genes_to_dict(genome: torch.Tensor | list) -> dict[str, float]:
    g = check_genes(genome)[0]
    return {name: float(v) for name, v in zip(GENE_NAMES, g.tolist(), strict=True)}


def genes_from_dict(data: dict[str, float]) -> torch.Tensor:
    """A genome ``(13,)`` from ``{gene name: value}``; missing or unknown names are refused."""
    missing = [k for k in GENE_NAMES if k not in data]
    unknown = [k for k in data if k not in GENE_NAMES]
    if missing or unknown:
        raise ValueError(f"genome must name exactly the genes {', '.join(GENE_NAMES)}; "
                         f"missing: {', '.join(missing) or 'none'}, unknown: {', '.join(unknown) or 'none'}")
    return check_genes([float(data[k]) for k in GENE_NAMES])[0]


def _neighbour_terms(pos: torch.Tensor, vel: torch.Tensor, r_sep: torch.Tensor, r_ali: torch.Tensor,
                     r_coh: torch.Tensor, gain: float) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Separation, alignment and cohesion ``(N, n, 2)`` for radii ``(N, n)`` (per agent's own role)."""
    n = pos.shape[1]
    delta = pos.unsqueeze(1) - pos.unsqueeze(2)  # (N, i, j, 2): p_j - p_i
    dist = delta.norm(dim=-1)  # (N, i, j)
    other = ~torch.eye(n, dtype=torch.bool, device=pos.device)
    safe = dist.clamp_min(1e-9)

    in_sep = (dist < r_sep.unsqueeze(-1)) & other
    push = (r_sep.unsqueeze(-1) - dist).clamp_min(0) * in_sep / safe  # (N, i, j)
    sep = -gain * (push.unsqueeze(-1) * delta).sum(dim=2)

    in_ali = ((dist < r_ali.unsqueeze(-1)) & other).to(pos.dtype)
    count_ali = in_ali.sum(-1, keepdim=True)
    ali = (in_ali @ vel) / count_ali.clamp_min(1)  # zero without neighbours

    in_coh = ((dist < r_coh.unsqueeze(-1)) & other).to(pos.dtype)
    count_coh = in_coh.sum(-1, keepdim=True)
    centroid = (in_coh @ pos) / count_coh.clamp_min(1)
    coh = gain * (centroid - pos) * (count_coh > 0)
    return sep, ali, coh


def desired_velocity(obs: torch.Tensor, genes: torch.Tensor, position_gain: float = POSITION_GAIN,
                     arrival_gain: float = ARRIVAL_GAIN) -> torch.Tensor:
    """Desired velocities ``(N, n, 2)`` for observations ``(N, n, 6)`` and per-environment genes ``(N, 13)``."""
    vel, pos = obs[..., 0:2], obs[..., 2:4]
    n = obs.shape[1]
    g = genes.to(obs.dtype)
    is_leader = torch.zeros(n, dtype=torch.bool, device=obs.device)
    is_leader[0] = True

    def per_agent(leader_idx: int, follower_idx: int) -> torch.Tensor:  # (N, n): the value of the agent's role
        return torch.where(is_leader, g[:, leader_idx:leader_idx + 1], g[:, follower_idx:follower_idx + 1])

    sep, ali, coh = _neighbour_terms(pos, vel, per_agent(_L_RS, _F_RS), per_agent(_L_RA, _F_RA),
                                     per_agent(_L_RC, _F_RC), position_gain)
    w_sep = per_agent(_L_WS, _F_WS).unsqueeze(-1)
    w_ali = per_agent(_L_WA, _F_WA).unsqueeze(-1)
    w_coh = per_agent(_L_WC, _F_WC).unsqueeze(-1)
    v_des = w_sep * sep + w_ali * ali + w_coh * coh

    goal_rel = obs[:, 0, 4:6]
    dist = goal_rel.norm(dim=-1, keepdim=True)
    speed = torch.minimum(g[:, _V_LEADER:_V_LEADER + 1], arrival_gain * dist)
    goal_vel = goal_rel / dist.clamp_min(1e-9) * speed
    v_des = v_des.clone()
    v_des[:, 0] = v_des[:, 0] + (1.0 - g[:, _L_WA:_L_WA + 1]) * goal_vel
    return v_des


def velocity_to_action(v_des: torch.Tensor, vel: torch.Tensor, physics: PhysicsParams,
                       deadband: float | torch.Tensor = 0.0) -> torch.Tensor:
    """The action (0..4) whose predicted next velocity is closest to ``v_des`` (ties → lower index).

    With a deadband, no-op is kept unless the best action brings the velocity error down by more
    than ``deadband`` (speed units), which stops agents from shoving each other inside a tight group.
    """
    table = torch.tensor(ACTION_VECTORS, dtype=vel.dtype, device=vel.device)  # (5, 2)
    nxt = (1.0 - physics.damping) * vel.unsqueeze(-2) + (physics.accel * physics.dt / physics.mass) * table
    err = (nxt - v_des.unsqueeze(-2)).norm(dim=-1)  # (..., 5)
    best = err.argmin(-1)
    gain = err[..., 0] - err.gather(-1, best.unsqueeze(-1)).squeeze(-1)
    return torch.where(gain > deadband, best, torch.zeros_like(best))


@dataclass
class ZhengFlocking:
    """The flocking controller for a population of genomes ``(P, 13)`` over ``P·B`` environments."""

    genes: torch.Tensor
    physics: PhysicsParams = PhysicsParams()
    name: str = "zheng"
    position_gain: float = POSITION_GAIN
    arrival_gain: float = ARRIVAL_GAIN
    deadband: float = DEADBAND

    def __post_init__(self) -> None:
        self.genes = check_genes(self.genes)

    @property
    def population(self) -> int:
        return self.genes.shape[0]

    def env_genes(self, batch: int) -> torch.Tensor:
        """Per-environment genes ``(batch, 13)``: environment e uses genome e // (batch / P)."""
        p = self.population
        if batch % p:
            raise ValueError(f"the batch of {batch} environments is not a multiple of the population of {p} genomes")
        return self.genes.repeat_interleave(batch // p, dim=0)

    def act(self, obs: torch.Tensor, generator: torch.Generator | None = None) -> torch.Tensor:
        if obs.dim() != 3 or obs.shape[-1] != 6:
            raise ValueError(f"obs must have shape (B, n, 6), got {tuple(obs.shape)}")
        genes = self.env_genes(obs.shape[0]).to(obs.device)
        v_des = desired_velocity(obs, genes, self.position_gain, self.arrival_gain)
        return velocity_to_action(v_des, obs[..., 0:2], self.physics, self.deadband)


def save_genome(path: str | Path, genome: torch.Tensor, *, position_gain: float = POSITION_GAIN,
                arrival_gain: float = ARRIVAL_GAIN, deadband: float = DEADBAND, **extra) -> Path:
    """Write a genome JSON (format, genes by name, the controller's fixed gains, plus any extra keys
    such as metrics and the command that made it)."""
    path = Path(path)
    data = {"format": GENOME_FORMAT, "schema_version": 1, "genes": genes_to_dict(genome),
            "controller": {"position_gain": position_gain, "arrival_gain": arrival_gain, "deadband": deadband}, **extra}
    path.write_text(json.dumps(data, indent=2))
    return path


def load_genome_controller(path: str | Path, name: str = "zheng") -> ZhengFlocking:
    """The controller of a genome JSON written by :func:`save_genome` (e.g. ``training/bundled/zheng.json``)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no genome file at {path}; train one with `leaderid train zheng`")
    try:
        data = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path} is not a genome JSON file ({exc})") from exc
    if not isinstance(data, dict) or data.get("format") != GENOME_FORMAT or not isinstance(data.get("genes"), dict):
        raise ValueError(f"{path} is not a {GENOME_FORMAT} file (expected keys 'format' and 'genes')")
    gains = data.get("controller", {})
    if not isinstance(gains, dict):
        raise ValueError(f"{path}: 'controller' must be an object with position_gain and arrival_gain")
    try:
        position_gain = float(gains.get("position_gain", POSITION_GAIN))
        arrival_gain = float(gains.get("arrival_gain", ARRIVAL_GAIN))
        deadband = float(gains.get("deadband", DEADBAND))
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{path}: position_gain, arrival_gain and deadband must be numbers ({exc})") from exc
    if not (position_gain > 0 and arrival_gain > 0 and deadband >= 0):
        raise ValueError(f"{path}: need position_gain > 0, arrival_gain > 0 and deadband >= 0, "
                         f"got {position_gain}, {arrival_gain}, {deadband}")
    return ZhengFlocking(genes_from_dict(data["genes"]), name=name, position_gain=position_gain,
                         arrival_gain=arrival_gain, deadband=deadband)
