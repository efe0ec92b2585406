"""``python -m pg_modules.app.report``: :func:`pg_modules.app.report.cli.main`."""

import sys

from pg_modules.app.report.cli import main

if __name__ == "__main__":
    sys.exit(main())
