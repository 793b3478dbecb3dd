"""Long computations written as generators: they yield their progress and return their result,
so a caller can show the progress, stop between steps (closing the generator), or just run them.
"""

import os
import threading

# How often (seconds) :func:`together` reports progress while its generators run.
PROGRESS_INTERVAL = 0.05


def run_to_end(steps):
    """The return value of the generator ``steps`` run to its end (its yields ignored)."""
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def rescaled(steps, fn):
    """Yield ``fn(value)`` for each value ``steps`` yields; return what it returns (for
    ``result = yield from rescaled(inner, lambda f: 0.5 * f)``)."""
    while True:
        try:
            value = next(steps)
        except StopIteration as done:
            return done.value
        yield fn(value)


def together(generators, workers=None):
    """Run independent step generators at once, each in a thread of its own: yields the mean of
    their latest fractions (at most every PROGRESS_INTERVAL seconds), returns their results in
    order.  What they run must release the GIL for this to gain (MuJoCo's rollouts do: two
    hands' simulations take about 0.6 of their time one after the other on two cores).

    ``workers``: at most this many at a time (default: the machine's cores); with one (or one
    generator) they run one after the other in the caller's thread, exactly as ``yield from``
    would.  Closing this generator stops every one of them between two of its steps (each is
    closed, so its clean-up runs); the first exception any raises is raised here once all
    have stopped."""
    gens = list(generators)
    n = len(gens)
    workers = min(n, max(1, int(workers if workers is not None else os.cpu_count() or 1)))
    if workers <= 1:
        results = []
        for k, g in enumerate(gens):
            results.append((yield from rescaled(g, lambda f, k=k: (k + f) / n)))
        return results
    fractions = [0.0] * n
    results = [None] * n
    errors = []
    stop = threading.Event()
    changed = threading.Condition()
    pending = list(range(n))  # generators not started yet, taken in order by the workers
    running = [workers]

    def work():
        while not stop.is_set():
            with changed:
                if not pending:
                    break
                k = pending.pop(0)
            g = gens[k]
            try:
                while not stop.is_set():
                    try:
                        f = next(g)
                    except StopIteration as done:
                        results[k], fractions[k] = done.value, 1.0
                        break
                    fractions[k] = float(f)
                else:
                    g.close()  # stopped between two steps: its clean-up runs
            except BaseException as exc:  # re-raised in the caller's thread
                errors.append(exc)
                stop.set()
        with changed:
            running[0] -= 1
            changed.notify_all()

    threads = [threading.Thread(target=work, daemon=True, name=f"relaxed_hand_worker_{k}") for k in range(workers)]
    for t in threads:
        t.start()
    try:
        while True:
            with changed:
                changed.wait_for(lambda: running[0] == 0, timeout=PROGRESS_INTERVAL)
                if running[0] == 0:
                    break
                fraction = sum(fractions) / n
            yield fraction
    finally:
        stop.set()
        for t in threads:
            t.join()
    if errors:
        raise errors[0]
    return results


__all__ = ["rescaled", "run_to_end", "together"]
