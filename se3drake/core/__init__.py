"""core: pure helpers with no Drake diagram of their own: geometry, jets, scalar helpers,
limits, errors, files and output folders. May import nothing of se3drake.
"""
