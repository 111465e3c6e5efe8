"""``python -m formopt``."""

import sys

try:
    from formopt.cli import main
except KeyboardInterrupt:  # Ctrl-C while NumPy loads: no traceback, the usual exit code
    sys.stderr.write("formopt: interrupted\n")
    raise SystemExit(130) from None

raise SystemExit(main())
