"""scenarios: the YAML schemas, their loading and validation (tracking, path, formation,
robustness specs, vehicle files). May import core and blocks. Must not import loops.
"""
