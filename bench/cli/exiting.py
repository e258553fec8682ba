"""A ``bench`` command's exit without the interpreter's teardown, after everything an exit must do.

Freeing the modules a campaign loaded (numba's compiled plant and LLVM, asammdf, pandas, cantools and canopen
objects) costs about 0.4 s of CPU at the end of every command, and the operating system frees the memory
anyway. The handler is registered before any other module registers one, so it runs last: non-daemon threads
have been joined, every other atexit handler (logging's flush, multiprocessing's finalizers) has run, and the
standard streams are flushed; then the process ends with the command's code. A command that ended in an
uncaught exception keeps Python's normal exit (and its traceback).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import sys

#: the command's exit code once it has one (empty: not a console command, or it raised)
_exit_code: list[int] = []


def exit_with(code: int) -> SystemExit:
    """The SystemExit that ends the console command with ``code``, its teardown skipped (see the module)."""
    _exit_code[:] = [code]
    return SystemExit(code)


def _end_without_teardown() -> None:
    if not _exit_code:
        return
    for stream in (sys.stdout, sys.stderr):
        # a reader that left, a closed stream: nothing more to say to it
        with contextlib.suppress(OSError, ValueError):
            stream.flush()
    os._exit(_exit_code[0])


atexit.register(_end_without_teardown)
