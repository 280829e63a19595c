"""Experiments on the simulator: the paper's self-play (and its
configuration, companion processes, tables and plots), synthetic data,
landing sweeps, benchmarks."""
