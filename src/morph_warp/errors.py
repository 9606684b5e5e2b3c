"""Errors that the command line reports as one line with exit code 2."""


class InputError(Exception):
    """A user-supplied file or argument is unusable. ``str(err)`` is the one-line message.

    Args:
        path: the offending file (or argument name); may be ``None``.
        problem: what is wrong, as a short phrase.
    """

    def __init__(self, path, problem: str):
        self.path = None if path is None else str(path)
        self.problem = problem
        super().__init__(f"{self.path}: {problem}" if self.path else problem)

    def __reduce__(self):
        # rebuilt from (path, problem), so that it crosses from a worker process unchanged
        return (type(self), (self.path, self.problem))
