"""Printing for the command lines and the loop, which a dead pipe must never stop."""

from __future__ import annotations

import os
import sys


def say(text: str, file=None) -> None:
    """Print, but never fail: a closed pipe (``| tee`` killed by Ctrl-C) must not cost a
    checkpoint. Once a stream's reader is gone, the stream goes to /dev/null (as Python's docs
    advise for SIGPIPE), so that no later write or the flush at exit fails either."""
    stream = file or sys.stdout
    try:
        print(text, file=stream, flush=True)
    except (BrokenPipeError, OSError, ValueError):
        try:
            os.dup2(os.open(os.devnull, os.O_WRONLY), stream.fileno())
        except (OSError, ValueError):
            pass
