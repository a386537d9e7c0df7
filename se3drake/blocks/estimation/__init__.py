"""blocks.estimation: sensors and the complementary filter. May import core.
"""
