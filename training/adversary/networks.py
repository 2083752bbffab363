"""Adversaries that name the leader of a team from positions alone, behind one interface.

Every model is an ``nn.Module`` with ``forward(positions) -> logits``: ``positions`` is
``(B, T, n, 2)`` float in display order (as in ``Episodes.positions``) and the logits are
``(B, T', n)``, one logit per agent at every step the model can predict. ``logits[:, t]`` uses the
frames ``0..t`` only, so a model with ``temporal = True`` returns ``T' = T`` and is what the
identity-hiding reward of stage 3 needs. A model that only predicts from the whole trajectory (the
Zheng CNN) returns ``T' = 1``, the prediction at the final frame.

Models (the paper's Table I; counts are ``num_params()``, all equal to the paper's):

- ``ScalableLSTM(hidden=12)``: one ``LSTM(2→12)`` over each agent's own ``(x, y)`` sequence
  (shared weights, all agents in one batched call), ``FC 12→12`` + tanh, dot product with a learned
  12-d leader embedding → one logit per agent. Any n, any length. 936 parameters: LSTM
  4·12·(2+12) weights + 2·4·12 biases (PyTorch keeps two bias vectors) = 768, FC 156, embedding 12.
- ``LSTMAdversary(n_agents=6)``: a 2-layer ``LSTM(2n→12)`` over the concatenated positions of all
  agents, ``FC 12→n``. 2,574 parameters at n = 6: layers 1248 + 1248, FC 78. (A single layer cannot
  give 2,574 at any integer hidden size; two layers of 12 give it exactly.) Fixed n, any length.
- ``ZhengCNN(n_agents=6, steps=51)``: ``Conv2d(steps→16, 3×3, padding 1)`` over the image
  ``[time as channels, agents, xy]``, BatchNorm, ReLU, max-pool 3×3 with stride 1 and padding 1,
  dropout 0.5, ``FC 192→512`` + ReLU, ``FC 512→n``. 109,286 parameters at n = 6, 51 frames: conv
  7,360, BN 32, FC 98,816 + 3,078. The count fixes a 16×6×2 = 192 feature map after pooling, so the
  pool must keep the 6×2 size (a 2×2 pool would give 48 features and 35,558 parameters); the
  3×3 / stride 1 pool is our choice among size-keeping pools. Fixed n and length; final step only.
- ``RandomGuess``: no parameters; a uniformly random guess at every step.
- ``SetObserver(hidden=96, heads=4)``: not in the paper; a stronger observer for the fresh-observer
  test. At each frame every agent is described relative to the team (offset from the centroid,
  velocity, velocity relative to the centroid's, displacement since the start, the centroid's
  displacement); a GRU shared by all agents runs over each agent's own sequence (causal), one layer
  of multi-head attention across the agents of a frame compares each agent with the others, and an
  MLP gives one logit per agent. Permutation-equivariant, any n, any length; about 10⁵ parameters.

``load_adversary("scalable_lstm")`` loads the bundled Scalable-LSTM (trained on Naive MARL);
``load_adversary(path)`` any adversary checkpoint written by ``save_adversary``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch import nn

__all__ = ["Adversary", "ScalableLSTM", "LSTMAdversary", "ZhengCNN", "RandomGuess", "SetObserver", "MODELS",
           "build_adversary", "load_adversary", "save_adversary", "BUNDLED_ADVERSARY",
           "available_adversaries"]

BUNDLED_ADVERSARY = Path(__file__).resolve().parents[1] / "bundled" / "scalable_lstm.pt"


class Adversary(nn.Module):
    """Common interface: shape checks, parameter count, probabilities and guesses."""

    name: str = "adversary"
    temporal: bool = True
    """Predicts at every step (from the frames so far) and takes any trajectory length."""
    any_team_size: bool = True
    """Takes any number of agents without retraining."""

    def config(self) -> dict[str, Any]:
        """Constructor keyword arguments; with ``name`` it rebuilds the model (checkpoints)."""
        return {}

    def num_params(self) -> int:
        return sum(p.numel() for p in self.parameters() if p.requires_grad)

    def expected_shape(self) -> str:
        return "(B, T, n, 2)"

    def check_input(self, positions: torch.Tensor) -> None:
        """Raise a ValueError that names the expected shape when ``positions`` does not fit."""
        if not torch.is_tensor(positions):
            raise ValueError(f"{self.name}: positions must be a torch tensor {self.expected_shape()}, got {type(positions).__name__}")
        if positions.dim() != 4 or positions.shape[-1] != 2:
            raise ValueError(f"{self.name}: positions must have shape {self.expected_shape()} "
                             f"(episodes, frames, agents, xy), got {tuple(positions.shape)}")
        if positions.shape[1] < 1 or positions.shape[2] < 1:
            raise ValueError(f"{self.name}: positions need at least one frame and one agent, got {tuple(positions.shape)}")
        if not positions.is_floating_point():
            raise ValueError(f"{self.name}: positions must be a float tensor, got {positions.dtype}")

    def predict_proba(self, positions: torch.Tensor) -> torch.Tensor:
        """``(B, T', n)`` probability of each agent being the leader (softmax over agents)."""
        return torch.softmax(self(positions), dim=-1)

    @torch.no_grad()
    def predict(self, positions: torch.Tensor) -> torch.Tensor:
        """``(B, T')`` the display slot the model names as the leader at each step it predicts."""
        return self(positions).argmax(dim=-1)

    def extra_repr(self) -> str:
        return f"params={self.num_params()}"


class ScalableLSTM(Adversary):
    """Shared per-agent LSTM + dot product with a leader embedding: any n, any length."""

    name = "scalable_lstm"
    temporal = True
    any_team_size = True

    def __init__(self, hidden: int = 12) -> None:
        super().__init__()
        if hidden < 1:
            raise ValueError(f"hidden must be >= 1, got {hidden}")
        self.hidden = hidden
        self.lstm = nn.LSTM(2, hidden)
        self.fc = nn.Linear(hidden, hidden)
        self.leader_embedding = nn.Parameter(torch.randn(hidden) / hidden ** 0.5)

    def config(self) -> dict[str, Any]:
        return {"hidden": self.hidden}

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        b, t, n, _ = positions.shape
        # Every agent is one sequence of the batch: one cuDNN-style call for all B·n agents,
        # time-major (the LSTM's native layout), so (T, B, n) needs no copy on the way in.
        seq = positions.transpose(0, 1).reshape(t, b * n, 2)
        h, _ = self.lstm(seq)  # (T, B·n, hidden)
        # tanh keeps FC meaningful: a linear FC before a dot product collapses into one vector.
        e = torch.tanh(self.fc(h))
        logits = e @ self.leader_embedding  # (T, B·n)
        return logits.view(t, b, n).transpose(0, 1)


class LSTMAdversary(Adversary):
    """One LSTM over the concatenated positions of all agents, FC to n logits: fixed n."""

    name = "lstm"
    temporal = True
    any_team_size = False

    def __init__(self, n_agents: int = 6, hidden: int = 12, layers: int = 2) -> None:
        super().__init__()
        if n_agents < 2 or hidden < 1 or layers < 1:
            raise ValueError(f"need n_agents >= 2, hidden >= 1, layers >= 1; got {n_agents}, {hidden}, {layers}")
        self.n_agents, self.hidden, self.layers = n_agents, hidden, layers
        self.lstm = nn.LSTM(2 * n_agents, hidden, num_layers=layers, batch_first=True)
        self.fc = nn.Linear(hidden, n_agents)

    def config(self) -> dict[str, Any]:
        return {"n_agents": self.n_agents, "hidden": self.hidden, "layers": self.layers}

    def expected_shape(self) -> str:
        return f"(B, T, {self.n_agents}, 2)"

    def check_input(self, positions: torch.Tensor) -> None:
        super().check_input(positions)
        if positions.shape[2] != self.n_agents:
            raise ValueError(f"{self.name}: this model was built for n = {self.n_agents} agents, expected positions "
                             f"{self.expected_shape()}, got {tuple(positions.shape)}; use scalable_lstm for other team sizes")

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        b, t, n, _ = positions.shape
        h, _ = self.lstm(positions.reshape(b, t, 2 * n))
        return self.fc(h)


class ZhengCNN(Adversary):
    """Zheng et al.'s CNN: the whole trajectory as an image with time as channels; final step only."""

    name = "cnn"
    temporal = False
    any_team_size = False

    def __init__(self, n_agents: int = 6, steps: int = 51, channels: int = 16, dropout: float = 0.5) -> None:
        super().__init__()
        if n_agents < 2 or steps < 1 or channels < 1 or not 0.0 <= dropout < 1.0:
            raise ValueError(f"need n_agents >= 2, steps >= 1, channels >= 1, 0 <= dropout < 1; "
                             f"got {n_agents}, {steps}, {channels}, {dropout}")
        self.n_agents, self.steps, self.channels, self.dropout_p = n_agents, steps, channels, dropout
        self.features = nn.Sequential(
            nn.Conv2d(steps, channels, kernel_size=3, padding=1),
            nn.BatchNorm2d(channels),
            nn.ReLU(),
            nn.MaxPool2d(kernel_size=3, stride=1, padding=1),
            nn.Dropout(dropout),
        )
        self.head = nn.Sequential(nn.Linear(channels * n_agents * 2, 512), nn.ReLU(), nn.Linear(512, n_agents))

    def config(self) -> dict[str, Any]:
        return {"n_agents": self.n_agents, "steps": self.steps, "channels": self.channels, "dropout": self.dropout_p}

    def expected_shape(self) -> str:
        return f"(B, {self.steps}, {self.n_agents}, 2)"

    def check_input(self, positions: torch.Tensor) -> None:
        super().check_input(positions)
        if positions.shape[1] != self.steps or positions.shape[2] != self.n_agents:
            raise ValueError(f"{self.name}: this model takes whole trajectories of {self.steps} frames and "
                             f"{self.n_agents} agents, expected positions {self.expected_shape()}, got "
                             f"{tuple(positions.shape)}; use scalable_lstm for partial trajectories or other team sizes")

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        x = self.features(positions)  # (B, T, n, 2) is already [channels=time, height=agents, width=xy]
        return self.head(x.flatten(1)).unsqueeze(1)  # (B, 1, n)


class RandomGuess(Adversary):
    """Chance: random logits, so that the guess is uniform; ``predict_proba`` is exactly 1/n."""

    name = "random"
    temporal = True
    any_team_size = True

    def __init__(self, seed: int = 0) -> None:
        super().__init__()
        self.seed = seed
        self._generator = torch.Generator().manual_seed(seed)

    def config(self) -> dict[str, Any]:
        return {"seed": self.seed}

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        noise = torch.rand(positions.shape[:3], generator=self._generator)
        return noise.to(device=positions.device, dtype=positions.dtype)

    def predict_proba(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        n = positions.shape[2]
        return torch.full(positions.shape[:3], 1.0 / n, dtype=positions.dtype, device=positions.device)


# --- a stronger observer than the paper's ------------------------------------------------------------

N_FEATURES = 12
DT = 0.1


def team_features(positions: torch.Tensor) -> torch.Tensor:
    """``(B, T, n, 2)`` positions → ``(B, T, n, 12)`` team-relative features (no absolute slot info)."""
    vel = torch.zeros_like(positions)
    vel[:, 1:] = (positions[:, 1:] - positions[:, :-1]) / DT
    centroid = positions.mean(dim=2, keepdim=True)
    c_vel = vel.mean(dim=2, keepdim=True)
    rel = positions - centroid
    since_start = positions - positions[:, :1]
    c_since = (centroid - centroid[:, :1]).expand_as(positions)
    speed = vel.norm(dim=-1, keepdim=True)
    rel_dist = rel.norm(dim=-1, keepdim=True)
    return torch.cat([rel * 4.0, vel, vel - c_vel, since_start, c_since, speed, rel_dist * 4.0], dim=-1)


class SetObserver(Adversary):
    """Per-agent GRU over team-relative features, attention across agents, one logit per agent."""

    name = "set_observer"
    temporal = True
    any_team_size = True

    def __init__(self, hidden: int = 96, heads: int = 4) -> None:
        super().__init__()
        if hidden < 1 or heads < 1 or hidden % heads:
            raise ValueError(f"hidden must be a positive multiple of heads, got hidden={hidden}, heads={heads}")
        self.hidden, self.heads = hidden, heads
        self.inp = nn.Linear(N_FEATURES, hidden)
        self.gru = nn.GRU(hidden, hidden)
        self.qkv = nn.Linear(hidden, 3 * hidden)
        self.proj = nn.Linear(hidden, hidden)
        self.norm = nn.LayerNorm(hidden)
        self.out = nn.Sequential(nn.Linear(2 * hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1))

    def config(self) -> dict[str, Any]:
        return {"hidden": self.hidden, "heads": self.heads}

    def _attend(self, h: torch.Tensor) -> torch.Tensor:
        """Multi-head scaled dot-product attention over the agents of each frame, ``(G, n, H)``."""
        g, n, _ = h.shape
        d = self.hidden // self.heads
        q, k, v = self.qkv(h).view(g, n, 3, self.heads, d).unbind(dim=2)  # each (G, n, heads, d)
        w = torch.softmax(torch.einsum("gihd,gjhd->ghij", q, k) / d ** 0.5, dim=-1)
        return torch.einsum("ghij,gjhd->gihd", w, v).reshape(g, n, self.hidden)

    def forward(self, positions: torch.Tensor) -> torch.Tensor:
        self.check_input(positions)
        b, t, n, _ = positions.shape
        x = torch.relu(self.inp(team_features(positions)))  # (B, T, n, H)
        seq = x.permute(1, 0, 2, 3).reshape(t, b * n, self.hidden)  # every agent one sequence
        h, _ = self.gru(seq)
        h = h.view(t, b, n, self.hidden).permute(1, 0, 2, 3).reshape(b * t, n, self.hidden)
        ctx = self.proj(self._attend(h))  # agents of the same frame see each other
        z = torch.cat([h, self.norm(ctx)], dim=-1)
        return self.out(z).view(b, t, n)


MODELS: dict[str, type[Adversary]] = {cls.name: cls for cls in (ScalableLSTM, LSTMAdversary, ZhengCNN, RandomGuess,
                                                                 SetObserver)}


def build_adversary(name: str, **kwargs: Any) -> Adversary:
    """A fresh (untrained) adversary by name: scalable_lstm, lstm, cnn, set_observer or random."""
    if name not in MODELS:
        raise ValueError(f"unknown adversary model {name!r}; choose one of {', '.join(MODELS)}")
    try:
        return MODELS[name](**kwargs)
    except TypeError as exc:
        raise ValueError(f"bad settings for adversary {name!r}: {exc}") from exc


def save_adversary(path: str | Path, model: Adversary, *, metrics: dict[str, Any] | None = None,
                   train_config: dict[str, Any] | None = None) -> Path:
    """A checkpoint of kind 'adversary' whose config rebuilds the model (name + kwargs)."""
    from training.checkpoint import save_checkpoint

    config = {"model": model.name, "kwargs": model.config(), "train": train_config or {}}
    return save_checkpoint(path, kind="adversary", config=config, state_dict=model.state_dict(), metrics=metrics)


def available_adversaries() -> list[str]:
    names = ["random"]
    if BUNDLED_ADVERSARY.is_file():
        names.insert(0, "scalable_lstm")
    return names


def load_adversary(name_or_path: str | Path) -> Adversary:
    """``scalable_lstm`` (the bundled checkpoint), ``random``, or the path of an adversary checkpoint.

    The model comes back in eval mode on the CPU; ``.to(device)`` it as needed.
    """
    from training.checkpoint import load_checkpoint, load_state_strict

    key = str(name_or_path)
    if key == "random":
        return RandomGuess().eval()
    if key == "scalable_lstm":
        if not BUNDLED_ADVERSARY.is_file():
            raise ValueError(f"the bundled Scalable-LSTM {BUNDLED_ADVERSARY} is missing; train one with "
                             "`leaderid adversary train --model scalable_lstm --controller naive` and pass its checkpoint path")
        path = BUNDLED_ADVERSARY
    elif key in MODELS:
        raise ValueError(f"there is no bundled {key!r} adversary; train one with `leaderid adversary train --model {key} "
                         f"--controller NAME` and pass its checkpoint path (bundled: {', '.join(available_adversaries())})")
    else:
        path = Path(key)
        if not path.is_file():
            raise ValueError(f"no adversary checkpoint at {path}; give {' or '.join(available_adversaries())} or the path of a checkpoint")
    payload = load_checkpoint(path, "adversary")
    config = payload.get("config", {})
    model = build_adversary(config.get("model", "?"), **config.get("kwargs", {}))
    load_state_strict(model, payload["state_dict"], path)
    model.metrics = payload.get("metrics", {})
    return model.eval()
