"""Process-pool helpers of the studies: ignoring SIGINT in workers and stopping or
terminating a pool.
"""

from __future__ import annotations

import signal
import threading
import time


def ignore_sigint():
    """Initializer of the pool's worker processes: Ctrl-C is the parent's to handle (it
    keeps the finished samples and stops the workers), so a SIGINT sent to the whole
    process group does not kill a worker in the middle of a sample."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def stop_pool(ex):
    """Stop a ProcessPoolExecutor now: cancel the queued work, do not wait for it, and
    terminate the worker processes still busy with a task.  A second Ctrl-C while it
    does so is ignored (in the main thread), so the pool is never left half stopped."""
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        terminate_pool(ex)
    finally:
        if main and previous is not None:
            signal.signal(signal.SIGINT, previous)


def terminate_pool(ex):
    procs = list((getattr(ex, "_processes", None) or {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        try:
            if p.is_alive():
                p.terminate()
        except (OSError, ValueError, AttributeError):
            pass
    deadline = time.monotonic() + 5.0
    for p in procs:
        try:
            p.join(max(0.0, deadline - time.monotonic()))
            if p.is_alive():
                p.kill()
                p.join(1.0)
        except (OSError, ValueError, AttributeError, AssertionError):
            pass
