"""The project's own error classes for bad input: the one base the command line reports.

``phagompi`` prints an :class:`InputError` as one line and exits with status 2 (the user's
input cannot run: a scene field out of range, an unusable checkpoint, a missing GPU library, a
grid too large for the memory).  Every other exception is a bug and shows its traceback.
Each subclass lives with the module that raises it (``SceneError`` in setup/scene.py,
``CheckpointError`` in io/checkpoint.py, ``BackendError`` in core/backend.py); InputError is a
ValueError so that callers catching ValueError keep working.
"""


class InputError(ValueError):
    """Input that cannot run, reported as one line naming the field or file (exit status 2)."""


class ResourceError(InputError):
    """The run needs more memory (host or GPU) than is available; the message says how much."""
