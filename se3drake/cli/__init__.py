"""cli: the ``se3drake`` command line (verbs and their options). May import every other
layer.
"""

from .app import main

__all__ = ["main"]
