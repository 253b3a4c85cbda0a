"""The bad-input catalogue of ``docs/reliability.md`` as the code answers it now: one markdown row per case.

Not a test (``tests/cli/test_cli_catalogue.py`` and ``tests/cli/test_probe.py`` are): it runs every case of
their catalogues in a temporary folder and prints ``| case | command (abridged) | the one line |``,
with the folder written ``DIR``, the shipped midtown network ``midtown.net.xml.gz``, and the ``--method
gh --out DIR/out`` / ``--out DIR/cmp`` every case shares left out. Paste its output into the doc::

    python benchmarks/catalogue_table.py > /tmp/catalogue.md
"""

from __future__ import annotations

import contextlib
import io
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the catalogues live with the tests that pin them (tests.support)

from rsopt.cli import main  # noqa: E402
from tests.support.catalogue import CATALOGUE, MIDTOWN, case_argv  # noqa: E402
from tests.support.probe import PROBE, probe_inputs  # noqa: E402

SHARED = (["--method", "gh", "--out", "{tmp}/out"], ["--out", "{tmp}/cmp"])


def _abridged(args: list[str]) -> list[str]:
    words = list(args)
    for shared in SHARED:
        for k in range(len(words) - len(shared) + 1):
            if words[k:k + len(shared)] == shared:
                del words[k:k + len(shared)]
                break
    return words


def main_table() -> int:
    print("| case | command (abridged) | the one line on stderr |")
    print("|---|---|---|")
    for name, args, _ in [*CATALOGUE, *PROBE]:
        with tempfile.TemporaryDirectory() as tmp:
            files = probe_inputs(Path(tmp))
            err = io.StringIO()
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                code = main(case_argv(args, files))
            line = err.getvalue().strip().splitlines()[-1] if err.getvalue().strip() else f"(exit {code})"
            command = " ".join(["rsopt", *case_argv(_abridged(args), files)])
            text = f"| {name} | `{command}` | `{line}` |"
            print(text.replace(tmp, "DIR").replace(str(MIDTOWN), "midtown.net.xml.gz").replace("`", "'")
                  .replace("| '", "| `", 2).replace("' |", "` |"), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main_table())
