"""A heartbeat on stderr for computations that may take more than a few seconds."""

from __future__ import annotations

import sys
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TextIO

__all__ = ["heartbeat"]


@contextmanager
def heartbeat(what: str, *, stream: TextIO | None = None, after_s: float = 3.0,
              every_s: float = 5.0, enabled: bool | None = None) -> Iterator[None]:
    """Print ``"{what}: N s elapsed..."`` every ``every_s`` once ``after_s`` have passed.

    Parameters
    ----------
    what : str
        What is being computed (e.g. ``"certify: exact, 300 robots"``).
    stream : text stream, optional
        Default ``sys.stderr``.
    enabled : bool, optional
        Default: only when ``stream`` is a terminal (logs and pipes stay clean).
    """
    out = sys.stderr if stream is None else stream
    on = out.isatty() if enabled is None else enabled
    if not on:
        yield
        return
    start = time.monotonic()
    done = threading.Event()

    def beat() -> None:
        wait = after_s
        while not done.wait(wait):
            out.write(f"{what}: {time.monotonic() - start:.0f} s elapsed...\n")
            out.flush()
            wait = every_s

    thread = threading.Thread(target=beat, daemon=True)
    thread.start()
    try:
        yield
    finally:
        done.set()
        thread.join()
