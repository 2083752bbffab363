"""The Zheng et al. baseline: Reynolds flocking with 13 genes, tuned by a genetic algorithm that is
co-optimised against a CNN observer."""
