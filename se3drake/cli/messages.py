"""The command line's one-line messages on stderr (``se3drake VERB: text``)."""

import sys


def say(verb, text):
    """One line on stderr, prefixed by the verb."""
    print(f"se3drake {verb}: {text}", file=sys.stderr)
