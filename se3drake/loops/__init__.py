"""loops: closed loops assembled from blocks (position, path-following, formation loops).
May import core and blocks. Must not import scenarios.
"""
