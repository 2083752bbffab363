"""Hand-written controllers: the Scripted PD baseline, the oracle (the physical reference row) and
the attention-check team in which only the leader moves."""
