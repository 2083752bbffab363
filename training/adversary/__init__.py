"""Observers that name the leader from positions alone: the networks (Scalable-LSTM, LSTM, CNN,
SetObserver), their datasets and training, Table I, hand-made rules, and the fresh-observer test."""
