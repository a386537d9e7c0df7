"""Errors a user sees, and the exit codes of the ``se3drake`` command.

=====  ====================================================================
code   meaning
=====  ====================================================================
0      the run completed (``"status": "completed"`` in its summary)
1      an internal error (a bug: rerun with ``--debug`` for the traceback)
2      bad input: a scenario file, a key, a value or an option (one line
       naming the file, the key path and the value); nothing was run
3      the run stopped at a singular configuration (``"status": "stopped"``)
4      the run diverged (``"status": "diverged"``)
5      a budget ran out (wall clock, steps or log memory; ``"status": "stopped"``)
130    interrupted by Ctrl-C (``"status": "interrupted"``)
=====  ====================================================================

The command prints one line for every error of codes 1-5 and no Python
traceback, unless ``--debug`` is given or ``SE3DRAKE_DEBUG=1`` is set.
"""

from __future__ import annotations


EXIT_OK = 0


EXIT_INTERNAL = 1


EXIT_INPUT = 2


EXIT_STOPPED = 3


EXIT_DIVERGED = 4


EXIT_BUDGET = 5


EXIT_INTERRUPTED = 130


class InputError(ValueError):
    """Bad input from the user (a file, a key, a value, an option): exit code 2.

    The message names where (file, key path or option) and the value."""


class RunStopped(RuntimeError):
    """A run that ended before its duration; ``status`` is ``stopped``,
    ``diverged`` or ``interrupted``, ``exit_code`` the command's exit code."""

    def __init__(self, message, status="stopped", exit_code=EXIT_STOPPED):
        super().__init__(message)
        self.status = status
        self.exit_code = exit_code


#: exit code per summary status.
STATUS_EXIT = {"completed": EXIT_OK, "stopped": EXIT_STOPPED, "diverged": EXIT_DIVERGED,
               "interrupted": EXIT_INTERRUPTED, "budget": EXIT_BUDGET}


def exit_code(status, budget=False):
    """The command's exit code for a summary's ``status``."""
    if status == "stopped" and budget:
        return EXIT_BUDGET
    return STATUS_EXIT[status]
