"""blocks.environment: wind, drag and wrench disturbances. May import core, blocks.vehicle
and blocks.estimation.
"""
