"""``python -m formopt``."""

from formopt.cli import main

raise SystemExit(main())
