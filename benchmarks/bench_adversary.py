"""Adversary speed: Scalable-LSTM inference on a batch of rollouts (stage 3's reward) and training.

    python benchmarks/bench_adversary.py [--threads 1]

Prints, for the Scalable-LSTM: episodes/s of one batched forward pass over (B·n, T, 2) against a
loop with one LSTM call per agent slot (same weights, same result), and the seconds per training
epoch on 800 episodes at batch sizes 20 and 100. Figures depend on the machine; nothing is asserted.
"""

from __future__ import annotations

import argparse
import time

import torch

from training.adversary.data import synthetic_episodes
from training.adversary.networks import ScalableLSTM
from training.adversary.train import TrainConfig, train_adversary


def per_agent_loop(model: ScalableLSTM, positions: torch.Tensor) -> torch.Tensor:
    """The naive way: one LSTM call per agent slot."""
    outs = []
    for j in range(positions.shape[2]):
        h, _ = model.lstm(positions[:, :, j].transpose(0, 1))
        outs.append(torch.tanh(model.fc(h)) @ model.leader_embedding)
    return torch.stack(outs, -1).transpose(0, 1)


def timed(fn, repeat: int = 5) -> float:
    fn()
    t0 = time.perf_counter()
    for _ in range(repeat):
        fn()
    return (time.perf_counter() - t0) / repeat


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = ScalableLSTM().eval()
    print(f"torch {torch.__version__}, {args.threads} thread(s)")
    print("| batch (episodes x 6 agents x 51 frames) | batched forward | per-agent loop | episodes/s (batched) |")
    print("|---|---|---|---|")
    for b in (10, 100, 1000):
        x = torch.randn(b, 51, 6, 2)
        with torch.no_grad():
            assert torch.allclose(model(x), per_agent_loop(model, x), atol=1e-5)
            t_batch = timed(lambda x=x: model(x))
            t_loop = timed(lambda x=x: per_agent_loop(model, x))
        print(f"| {b} | {t_batch * 1e3:.1f} ms | {t_loop * 1e3:.1f} ms | {b / t_batch:,.0f} |")
    train = synthetic_episodes(1000, seed=0)
    print("\n| training batch size | s/epoch (800 episodes, Scalable-LSTM) |")
    print("|---|---|")
    for bs in (20, 100):
        r = train_adversary(train, TrainConfig(epochs=3, batch_size=bs, patience=10), progress=False)
        print(f"| {bs} | {r.metrics['train_seconds'] / r.metrics['epochs_run']:.2f} |")


if __name__ == "__main__":
    main()
