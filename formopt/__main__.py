"""``python -m formopt`` and the ``formopt`` console script."""

import os
import signal
import sys


def _interrupted(signum: int, frame: object) -> None:
    # A KeyboardInterrupt raised inside the import machinery can surface as an
    # "Exception ignored ... Traceback" that no try/except sees: leave at once instead.
    os.write(2, b"formopt: interrupted\n")
    os._exit(128 + signum)


def run() -> int:
    """Run the CLI; a signal during start-up (NumPy, SciPy loading) is one line, no traceback."""
    previous = {s: signal.signal(s, _interrupted) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        from formopt.cli import main
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    return main()


if __name__ == "__main__":
    sys.exit(run())
