"""studies: analyses built on runs (Monte Carlo, robustness, delay margin, stability,
benchmarks, comparisons). May import core, blocks, loops, scenarios, run.
"""
