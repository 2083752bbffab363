"""The learned team: the graph-attention policy, PPO on the batched simulator, and the hiding
rewards of Ours (frozen adversary), Co-trained (adapting adversary) and Robust (a population)."""
