"""blocks.vehicle: the rigid-body plant and the vehicles (quadrotor, coaxial helicopter,
satellite, underwater vehicle, actuators). May import core.
"""
