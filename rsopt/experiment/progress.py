"""Progress on stderr: a tqdm bar on a terminal, plain lines now and then elsewhere (logs, CI, pipes).

Progress only observes; it never changes a run. ``rsopt run`` shows :class:`RunProgress` (simulated
time against the run's end, or measured deliveries against the target); ``rsopt compare`` shows
:class:`SweepProgress` (runs done of the total, and what is running).
"""

from __future__ import annotations

import sys
import time
from typing import Any

#: Seconds between plain progress lines when stderr is not a terminal.
LINE_EVERY_S = 30.0


class RunProgress:
    """A run monitor that shows how far a run is: deliveries of the target, or time of the end time."""

    def __init__(self, *, label: str, end_time: float | None, deliveries: int | None, enabled: bool = True,
                 stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.label = label
        self.deliveries = deliveries
        self.end_time = end_time
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._bar: Any = None
        self._next = time.monotonic() + LINE_EVERY_S
        self._tick = 0.0
        if self.tty:
            from tqdm import tqdm

            total = deliveries if deliveries is not None else end_time
            unit = "deliveries" if deliveries is not None else "sim s"
            self._bar = tqdm(total=total, unit=unit, desc=label, file=self.stream, dynamic_ncols=True, leave=False,
                             bar_format="{desc}: {percentage:3.0f}%|{bar}| {n:.0f}/{total:.0f} {unit} [{elapsed}]")

    def __call__(self, t: float, measured: int) -> None:
        if not self.enabled:
            return
        now = time.monotonic()
        if self._bar is not None:
            if now - self._tick < 0.2:
                return
            self._tick = now
            self._bar.n = measured if self.deliveries is not None else min(t, self.end_time or t)
            self._bar.set_postfix_str(f"t={t:.0f} s", refresh=True)
        elif now >= self._next:
            self._next = now + LINE_EVERY_S
            goal = f"{measured}/{self.deliveries} measured deliveries" if self.deliveries is not None else \
                f"{t:.0f}/{self.end_time:.0f} simulated s"
            print(f"rsopt: {self.label}: t={t:.0f} s, {goal}", file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


class SweepProgress:
    """Runs done of the total, and the running runs' simulated time: a bar on a terminal, lines elsewhere."""

    def __init__(self, total: int, done: int, *, enabled: bool = True, stream: Any = None) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.total, self.done = total, done
        self.enabled = enabled
        self.tty = enabled and hasattr(self.stream, "isatty") and self.stream.isatty()
        self._bar: Any = None
        self._last_line = time.monotonic()  # the first "running" line after LINE_EVERY_S
        self.current = ""
        if self.tty:
            from tqdm import tqdm

            self._bar = tqdm(total=total, initial=done, unit="run", file=self.stream, dynamic_ncols=True)
        elif enabled:
            print(f"compare: {total} runs, {done} already finished", file=self.stream, flush=True)

    def running(self, text: str) -> None:
        self.current = text
        if self._bar is not None:
            self._bar.set_postfix_str(text, refresh=True)
        elif self.enabled and time.monotonic() - self._last_line > LINE_EVERY_S:
            self._last_line = time.monotonic()
            print(f"compare: {self.done}/{self.total} runs done; running {text}", file=self.stream, flush=True)

    def finished(self, row: dict[str, Any]) -> None:
        self.done += 1
        text = f"{row['variant']} on {row['instance']} seed {row['seed']}: {row['status']}"
        if self._bar is not None:
            self._bar.update(1)
            if row["status"] != "ok":
                self._bar.write(f"compare: {text}")
        elif self.enabled:
            ws = row["weighted_sum"]
            extra = f", WS {ws:.4f}" if ws is not None else ""
            print(f"compare: {self.done}/{self.total} {text}{extra}, {row['wall_s']:.1f} s",
                  file=self.stream, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
