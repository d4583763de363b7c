"""What the commands that run many items share: the report directory of each item and a
progress line on stderr."""

from __future__ import annotations

import sys
import time
from pathlib import Path


class Progress:
    """One status line on stderr (only on a terminal), at most twice a second: with several
    logs (or trajectories: ``what``), those done of the total and an ETA; locally, the
    current log's sample count and, where the reader knows its share of the input (CSV,
    rosbag2 with metadata.yaml), the percentage and the log's ETA."""

    def __init__(self, total: int, enabled: bool, what: str = "logs") -> None:
        self.total = total
        self.what = what
        self.enabled = enabled and sys.stderr.isatty()
        self.done_logs = 0
        self.t0 = time.monotonic()
        self.name = ""
        self.samples = 0
        self.fraction: float | None = None
        self.t_log = self.t0
        self.shown = 0.0
        self.width = 0

    def start(self, name: str) -> None:
        self.name, self.samples, self.fraction = name, 0, None
        self.t_log = time.monotonic()
        self._show()

    def __call__(self, samples: int, fraction: float | None = None) -> None:
        now = time.monotonic()
        if now - self.shown >= 0.5:          # at most twice a second
            self.samples, self.fraction = samples, fraction
            self._show()

    def log_done(self, done: int) -> None:
        self.done_logs = done
        self.name, self.samples = "", 0
        self._show()

    def _show(self) -> None:
        if not self.enabled:
            return
        parts = []
        if self.total > 1:
            eta = ""
            if self.done_logs:
                left = (time.monotonic() - self.t0) / self.done_logs * (self.total
                                                                         - self.done_logs)
                eta = f", ETA {mmss(left)}"
            parts.append(f"[{self.done_logs}/{self.total} {self.what}{eta}]")
        if self.name:
            parts.append(f"{self.name}: {self.samples} samples" if self.samples else self.name)
        if self.name and self.fraction:
            left = (time.monotonic() - self.t_log) * (1 - self.fraction) / self.fraction
            parts.append(f"({100 * self.fraction:.0f} %, ETA {mmss(left)})")
        text = " ".join(parts)
        self.shown = time.monotonic()
        sys.stderr.write("\r" + text.ljust(self.width))
        sys.stderr.flush()
        self.width = len(text)

    def close(self) -> None:
        if self.enabled and self.width:
            sys.stderr.write("\r" + " " * self.width + "\r")
            sys.stderr.flush()
            self.width = 0


def mmss(seconds: float) -> str:
    s = int(seconds)
    return f"{s // 60}:{s % 60:02d}" if s < 3600 else f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def report_dirs(logs: list[Path], out: Path | None,
                reserved: tuple[str, ...] = ("summary.json", "summary.md")
                ) -> list[Path | None]:
    """The report directory of each log: ``out`` itself for one log, else ``out/<log
    name>`` (``.2``, ``.3``, ... for repeated names); ``None`` without ``out``."""
    if out is None:
        return [None for _ in logs]
    if len(logs) == 1:
        return [out]
    used: set[str] = set(reserved)
    subs: list[Path | None] = []
    for p in logs:
        name, k = p.name, 1
        while name in used:
            k += 1
            name = f"{p.name}.{k}"
        used.add(name)
        subs.append(out / name)
    return subs


PHASES = {"read_log": "logs read", "prepare_log": "logs' rows built",
          "_noise_lp": "noise bounds (level 2)", "_bound_group": "bound groups (level 2)",
          "level1_log": "logs' level-1 rows", "compare_log": "logs replayed"}
"""The phases of ``calibrate`` (its mapper's functions) as the progress line names them."""


class PhaseProgress:
    """``on_done(phase, done, total)`` of a mapper as a :class:`Progress` line per phase:
    ``[3/8 logs read, ETA 0:12]`` (on a terminal only)."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.phase = ""
        self.line: Progress | None = None

    def __call__(self, phase: str, done: int, total: int) -> None:
        if phase != self.phase or self.line is None:
            self.close()
            self.phase = phase
            self.line = Progress(max(total, 2), self.enabled, PHASES.get(phase, phase))
        self.line.log_done(done)

    def close(self) -> None:
        if self.line is not None:
            self.line.close()
