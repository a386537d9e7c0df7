"""blocks.reference: reference trajectories with exact derivatives (analytic curves,
minimum-snap waypoints) and their LeafSystem. May import core.
"""
