"""api: the Python API, one function per verb (:mod:`se3drake.api.verbs`), and the one
table of scenario kinds every verb dispatches through (:mod:`se3drake.api.kinds`).
May import every layer below the CLI (reports, studies, run, loops, scenarios, blocks,
core).
"""
