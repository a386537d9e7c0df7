"""blocks.control: thrust, attitude extraction and attitude tracking laws (Chapters 4-6)
and their LeafSystems. May import core and blocks.vehicle, blocks.estimation,
blocks.reference.
"""
