"""run: simulate, the run watch, the compiled backend, run summaries and tables. May import
core, blocks, loops, scenarios.
"""
