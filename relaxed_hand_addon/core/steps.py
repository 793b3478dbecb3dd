"""Long computations written as generators: they yield their progress and return their result,
so a caller can show the progress, stop between steps (closing the generator), or just run them.
"""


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


__all__ = ["rescaled", "run_to_end"]
