"""The ``shearjam`` command that the package installs: the binary's command
line, run by the package's compiled module (the same Rust code, not a second
program)."""

import os
import signal
import sys


def main(argv=None):
    """Runs ``shearjam ARGS...`` and returns its exit code, the binary's: 0
    done, 1 a failure, 2 bad input, 3 interrupted after a checkpoint, 4
    (``sweep run``) points left to another process.

    Without ``argv`` it is the installed command: the arguments are
    ``sys.argv[1:]``, and Ctrl-C, SIGTERM and SIGUSR1 are the program's as
    in the binary (at their defaults until ``run``, ``sweep run`` or
    ``reproduce`` installs its handlers: a checkpoint, then exit 3; a second
    Ctrl-C exits 130 at once). With ``argv`` (a list of arguments, from
    Python code) Python's own SIGINT handler stays: Ctrl-C checkpoints the
    run, and once the command returns Python raises KeyboardInterrupt.
    Python ignores SIGPIPE, as the binary does: a write to a closed pipe
    fails, and the program ends quietly as the binary does.
    """
    program = None
    if argv is None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        argv = sys.argv[1:]
        # The program a job script (`sweep slurm`) runs: this command's
        # file (not the Python interpreter).
        here = os.path.abspath(sys.argv[0]) if sys.argv and sys.argv[0] else ""
        if os.path.isfile(here) and os.access(here, os.X_OK):
            program = here
    from . import _shearjam

    return _shearjam.cli_main(["shearjam"] + list(argv), program)


if __name__ == "__main__":
    sys.exit(main())
