"""blocks: the Drake LeafSystems and the laws they wrap (control, vehicle, environment,
estimation, reference, path_following, formation). May import core. Inside blocks,
vehicle, estimation and reference come first; environment and control may import them;
formation, path_following and sample_and_hold may import all of those.
"""
