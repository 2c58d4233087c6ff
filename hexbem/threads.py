"""Run a few independent callables on threads while the calling thread reports progress and stays interruptible.

The far field's fit uses it for its two mirror parities (:mod:`hexbem.lanczos`: the recurrences;
:func:`hexbem.modal.modal_fit`: the eigen-solves). The calling thread only waits and polls, so progress bars
are drawn from one thread, and a Ctrl-C stops the work at once.

>>> on_threads([lambda: 1, lambda: 2])
[1, 2]
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait

__all__ = ["Stopped", "on_threads"]


class Stopped(Exception):
    """Raised by a job on a worker thread that gave up (it found the ``stop`` event of :func:`on_threads` set)
    because the calling thread stopped waiting for it."""


def on_threads(jobs, workers: int = 2, poll=None, on_done=None, stop=None):
    """The results of the callables ``jobs`` (in their order), run on up to ``workers`` threads.

    The calling thread waits, calling ``poll()`` about every 0.2 s and ``on_done()`` as each job finishes, so
    that progress is reported from it only. If it is interrupted (Ctrl-C) or a job fails, the jobs not yet
    started are cancelled and the :class:`threading.Event` ``stop`` is set for running jobs that check it;
    the exception is raised at once, without waiting for them.
    """
    results = [None] * len(jobs)
    pool = ThreadPoolExecutor(max_workers=max(1, min(workers, len(jobs))))
    futures = {pool.submit(job): i for i, job in enumerate(jobs)}
    try:
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            for f in finished:
                results[futures[f]] = f.result()
                if on_done is not None:
                    on_done()
            if poll is not None:
                poll()
    except BaseException:
        if stop is not None:
            stop.set()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return results
