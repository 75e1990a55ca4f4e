"""What every console tool of the workspace shares: one way to report bad input.

A tool that cannot do what it was asked prints ``<prog>: error: <reason>`` on stderr (argparse's
own form) and exits with code 2, never with a traceback; an output it cannot write is such an
error too, named with its path.
"""
from __future__ import annotations

from collections.abc import Callable
import os
import sys

EXIT_BAD_INPUT = 2


def fail(prog: str, reason: object) -> int:
    """Print ``<prog>: error: <reason>`` on stderr; return the exit code of bad input (2)."""
    print(f'{prog}: error: {reason}', file=sys.stderr)
    return EXIT_BAD_INPUT


def write_outputs(prog: str, where: str | os.PathLike[str], write: Callable[[], object],
                  done: str | None = None) -> int:
    """Run ``write`` (which writes into ``where``), print ``done``, return the exit code.

    An ``OSError`` of ``write`` becomes ``<prog>: error: cannot write <where>: ...`` and exit
    code 2; ``done`` defaults to ``wrote <where>``.
    """
    try:
        write()
    except OSError as err:
        return fail(prog, f'cannot write {where}: {err}')
    print(done if done is not None else f'wrote {where}')
    return 0
