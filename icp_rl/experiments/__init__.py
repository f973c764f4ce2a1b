"""Reproductions of the paper's experiments, shared by ``make demo``, the command line and
``benchmarks/``."""
