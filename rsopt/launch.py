"""The ``rsopt`` console command: the CLI loaded under the same Ctrl-C rule as the rest of it.

Loading the CLI takes about a second (numpy, scipy, pandas). A Ctrl-C in that second would print a
traceback from whichever import it hit; here it ends the command like a Ctrl-C later does: one line,
exit code 130. The import is inside the function for that reason alone; no cycle hides behind it.
"""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from rsopt.cli import main as cli_main
    except KeyboardInterrupt:
        print("rsopt: interrupted", file=sys.stderr)
        return 130
    return cli_main()


if __name__ == "__main__":
    sys.exit(main())
