"""blocks.path_following: the path-following law of Chapter 3 (paths, Taylor jets, the law,
its LeafSystem). May import core and the lower blocks sub-packages.
"""
