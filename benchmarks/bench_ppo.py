"""PPO throughput: rollout and update frames/s measured separately, and the time for a budget.

    python benchmarks/bench_ppo.py                  # 100k frames, fp32 and bf16 autocast side by side
    python benchmarks/bench_ppo.py --frames 1000000 # the paper's budget, end to end

Prints JSON lines, one per setting.
"""

from __future__ import annotations

import argparse
import json

import torch

from training.team.ppo import PPOConfig, cpu_has_fast_bf16, train_ppo


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--n-envs", type=int, default=PPOConfig().n_envs)
    ap.add_argument("--threads", type=int, default=0)
    args = ap.parse_args()
    settings = [False, True] if cpu_has_fast_bf16() else [False]
    for bf16 in settings:
        cfg = PPOConfig(frames=args.frames, n_envs=args.n_envs, bf16=bf16, threads=args.threads, select_episodes=0)
        res = train_ppo(cfg, progress=False)
        frames = cfg.updates * cfg.frames_per_update
        print(json.dumps({
            "frames": frames, "bf16": bf16, "threads": torch.get_num_threads(), "n_envs": cfg.n_envs,
            "seconds": round(res.seconds, 1), "frames_per_s": round(frames / res.seconds),
            "rollout_frames_per_s": round(res.rollout_frames_per_s), "update_frames_per_s": round(res.update_frames_per_s),
            "projected_seconds_for_1e6_frames": round(res.seconds * 1e6 / frames, 1),
        }), flush=True)


if __name__ == "__main__":
    main()
