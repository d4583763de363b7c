"""CSV log reader (pandas, chunked): iacli's layout, PlotJuggler exports, ``rostopic echo -p``.

Layouts, detected from the header (docs/logs.md):

1. iacli: ``time`` (or ``t``) in s; per joint ``<joint>/position``, ``<joint>/velocity``
   (optional: NaN), ``<joint>/effort``, optional ``<joint>/desired_position``,
   ``desired_velocity``, ``desired_acceleration``.
2. PlotJuggler: first column ``__time`` (or ``time``) in s; ``/<topic>/<joint>/position``,
   ``.../velocity``, ``.../effort``; with ``time_source="header"`` the topic's
   ``/<topic>/header/stamp`` column is used when present.
3. ``rostopic echo -p``: ``%time`` (receive time, ns), ``field.header.stamp`` (ns),
   ``field.name0..``, ``field.position0..``, ``field.velocity0..``, ``field.effort0..``;
   names are per row and mapped by name.

Leading lines starting with ``#`` are comments (``# unit_note: ...`` is returned as
``report.unit_note``). A last line without a newline is a cut row: dropped, reported as
truncation.
"""

from __future__ import annotations

import io
import logging
import re
import warnings
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np

from iacli.errors import LogError
from iacli.logs.base import FloatArray, LogChunk, LogReport, LogSpec
from iacli.logs.hygiene import Block, Hygiene
from iacli.logs.stream import DESIRED_FIELDS, check_joints, one_line, seconds

log = logging.getLogger(__name__)

_HEAD_LIMIT = 1 << 20
_ROWS = 32768
MEASURED = ("position", "velocity", "effort")


@dataclass
class _Plan:
    layout: str  # "iacli" | "plotjuggler" | "rostopic"
    time: str  # time column
    stamp: str | None = None  # header stamp column (plotjuggler, rostopic)
    cols: dict[str, list[str | None]] = field(default_factory=dict)  # field -> per joint
    ros_k: int = 0  # rostopic: number of name columns
    desired: tuple[str, ...] = ()


class _Head(io.RawIOBase):
    """The first ``limit`` bytes of a binary file (to leave out a cut last line)."""

    def __init__(self, fh: io.BufferedReader, limit: int) -> None:
        self.fh = fh
        self.left = limit

    def readable(self) -> bool:
        return True

    def readinto(self, b: Any) -> int:
        n = min(len(b), self.left)
        if n <= 0:
            return 0
        data = self.fh.read(n)
        b[:len(data)] = data
        self.left -= len(data)
        return len(data)


class CsvReader:
    """A CSV log opened for reading (see the module docstring for the layouts)."""

    def __init__(self, path: Path, spec: LogSpec) -> None:
        self._raw: BinaryIO | None = None      # the file while chunks() reads it
        self.path = path
        self.spec = spec
        self.report = LogReport(str(path), "csv")
        size = path.stat().st_size
        if size == 0:
            raise LogError(f"{path}: the file is empty")
        header, self.comments, self.header_bytes = self._header(path)
        self.plan = self._plan(header)
        self.report.format = f"csv ({self.plan.layout})"
        self.report.has_desired = self.plan.desired
        self.limit = size
        with path.open("rb") as fh:
            fh.seek(size - 1)
            if fh.read(1) != b"\n":
                fh.seek(max(0, size - _HEAD_LIMIT))
                tail = fh.read()
                cut = tail.rfind(b"\n")
                self.limit = size - len(tail) + cut + 1
                self.report.truncated = True
                self.report.lost = f"1 partial row ({size - self.limit} bytes) at the end"
                self.report.warnings.append("the last line has no newline (cut file): "
                                            "dropped")
        self._used = False

    # -- header ---------------------------------------------------------------------------

    def _header(self, path: Path) -> tuple[list[str], int, int]:
        with path.open("rb") as fh:
            head = fh.read(_HEAD_LIMIT)
        comments = 0
        pos = 0
        while True:
            end = head.find(b"\n", pos)
            if end < 0:
                raise LogError(f"{self.path}: no complete header line in the first "
                               f"{min(len(head), _HEAD_LIMIT)} bytes (not a CSV log)")
            line = head[pos:end]
            try:
                text = line.decode("utf-8").strip("\r\n\ufeff")
            except UnicodeDecodeError:
                raise LogError(f"{self.path}: not a text CSV file (invalid UTF-8 in line "
                               f"{comments + 1})") from None
            if text.startswith("#"):
                m = re.match(r"#\s*unit_note:\s*(.*)", text)
                if m:
                    self.report.unit_note = m.group(1).strip()
                comments += 1
                pos = end + 1
                continue
            if "\x00" in text:
                raise LogError(f"{self.path}: not a text CSV file (NUL bytes in the header)")
            return [c.strip() for c in text.split(",")], comments, end + 1

    def _plan(self, cols: list[str]) -> _Plan:
        spec, p = self.spec, self.path
        have = set(cols)
        dup = sorted({c for c in cols if cols.count(c) > 1 and c})
        if dup:
            raise LogError(f"{p}: column(s) {', '.join(dup[:5])} appear more than once")
        if "%time" in have and any(c.startswith("field.name") for c in cols):
            return self._plan_rostopic(cols)
        tcol = next((c for c in ("time", "t") if c in have), None)
        engine = [c for c in cols if c.endswith("/position") and not c.startswith("/")]
        if tcol is not None and engine:
            return self._plan_engine(cols, tcol, engine)
        slash = [c for c in cols if c.startswith("/") and c.endswith("/position")]
        if cols and cols[0] in ("__time", "time") and slash:
            return self._plan_plotjuggler(cols, slash)
        shown = ", ".join(cols[:6]) + (" ..." if len(cols) > 6 else "")
        if tcol is None and engine:
            raise LogError(f"{p}: no time column (t or time); header: {shown}")
        raise LogError(f"{p}: unrecognised CSV header ({shown}): expected iacli's layout "
                       "(time, <joint>/position, <joint>/effort ...), a PlotJuggler export "
                       "(__time, /<topic>/<joint>/position ...) or rostopic echo -p "
                       f"(%time, field.name0, field.position0 ...); joints {spec.joints}")

    def _need_effort(self, missing: list[str]) -> None:
        if missing:
            raise LogError(f"{self.path}: no effort column(s) {', '.join(missing[:4])}"
                           f"{' ...' if len(missing) > 4 else ''}: the detector needs the "
                           "measured effort")

    def _plan_engine(self, cols: list[str], tcol: str, engine: list[str]) -> _Plan:
        have = set(cols)
        joints_in = [c[: -len("/position")] for c in engine]
        check_joints(str(self.path), self.spec, joints_in)
        plan = _Plan("iacli", tcol)
        for f in (*MEASURED, *DESIRED_FIELDS):
            plan.cols[f] = [f"{j}/{f}" if f"{j}/{f}" in have else None for j in self.spec.joints]
        self._need_effort([f"{j}/effort" for j, c in
                           zip(self.spec.joints, plan.cols["effort"], strict=True)
                           if c is None])
        plan.desired = tuple(f for f in DESIRED_FIELDS if any(plan.cols[f]))
        for f in plan.desired:
            if not all(plan.cols[f]):
                miss = [j for j, c in zip(self.spec.joints, plan.cols[f], strict=True)
                        if c is None]
                self.report.warnings.append(f"no {f} column for {', '.join(miss)}: NaN")
        self._extra(joints_in)
        if self.spec.time_source == "log":
            self.report.warnings.append(f"time_source 'log': the file has one time column "
                                        f"({tcol!r}), used as is")
        self.report.time_source = f"column {tcol}"
        return plan

    def _plan_plotjuggler(self, cols: list[str], slash: list[str]) -> _Plan:
        spec = self.spec
        prefixes: dict[str, set[str]] = {}
        for c in slash:
            head = c[: -len("/position")]
            cut = head.rfind("/")
            if cut > 0:
                prefixes.setdefault(head[:cut], set()).add(head[cut + 1:])
        if not prefixes:
            raise LogError(f"{self.path}: no /<topic>/<joint>/position columns")
        want = spec.joint_states_topic
        if want and want in prefixes:
            topic = want
        else:
            topic = max(sorted(prefixes), key=lambda t: len(prefixes[t] & set(spec.joints)))
        joints_in = sorted(prefixes[topic])
        check_joints(str(self.path), spec, joints_in, f"PlotJuggler topic {topic}")
        have = set(cols)
        plan = _Plan("plotjuggler", cols[0])
        for f in MEASURED:
            plan.cols[f] = [f"{topic}/{j}/{f}" if f"{topic}/{j}/{f}" in have else None
                            for j in spec.joints]
        self._need_effort([f"{topic}/{j}/effort" for j, c in
                           zip(spec.joints, plan.cols["effort"], strict=True)
                           if c is None])
        stamp = f"{topic}/header/stamp"
        if spec.time_source == "header" and stamp in have:
            plan.stamp = stamp
            self.report.time_source = "header"
        else:
            self.report.time_source = f"column {cols[0]}"
        self._extra(joints_in)
        self.report.topics["joint_states"] = topic
        return plan

    def _plan_rostopic(self, cols: list[str]) -> _Plan:
        have = set(cols)
        k = 0
        while f"field.name{k}" in have:
            k += 1
        if not k:
            raise LogError(f"{self.path}: no field.name0 column")
        plan = _Plan("rostopic", "%time", ros_k=k)
        plan.stamp = "field.header.stamp" if "field.header.stamp" in have else None
        for f in MEASURED:
            plan.cols[f] = [f"field.{f}{i}" if f"field.{f}{i}" in have else None
                            for i in range(k)]
        if not any(plan.cols["position"]):
            raise LogError(f"{self.path}: no field.position0 column")
        if not any(plan.cols["effort"]):
            self._need_effort(["field.effort0"])
        if self.spec.time_source == "header" and plan.stamp:
            self.report.time_source = "header"
        else:
            self.report.time_source = "log"
            if self.spec.time_source == "header":
                self.report.warnings.append("no field.header.stamp column: used %time")
        self._check_first_row(plan)
        return plan

    def _check_first_row(self, plan: _Plan) -> None:
        """LogError when the first data row lacks a configured joint."""
        import pandas as pd

        cols = [f"field.name{i}" for i in range(plan.ros_k)]
        try:
            first = pd.read_csv(self.path, skiprows=self.comments, usecols=cols, nrows=1,
                                dtype=str, index_col=False, encoding_errors="replace")
        except (ValueError, OSError, pd.errors.ParserError, pd.errors.EmptyDataError):
            return
        if len(first):
            names = [str(x) for x in first.iloc[0].tolist() if isinstance(x, str) and x]
            check_joints(str(self.path), self.spec, names, "file's first row")

    def _extra(self, joints_in: list[str]) -> None:
        extra = sorted(set(joints_in) - set(self.spec.joints))
        if extra:
            self.report.warnings.append("ignored joints not in the configuration: "
                                        + ", ".join(extra))

    # -- data -----------------------------------------------------------------------------

    def _usecols(self) -> list[str]:
        plan = self.plan
        out = [plan.time] + ([plan.stamp] if plan.stamp else [])
        if plan.layout == "rostopic":
            out += [f"field.name{i}" for i in range(plan.ros_k)]
        for f in (*MEASURED, *plan.desired):
            out += [c for c in plan.cols[f] if c]
        return list(dict.fromkeys(out))

    def fraction(self) -> float | None:
        """The share of the file read so far (bytes; ``None`` before :meth:`chunks`)."""
        raw = self._raw
        if raw is None or raw.closed:
            return None if raw is None else 1.0
        return min(1.0, float(raw.tell()) / max(1, self.limit))

    def chunks(self, size: int = 65536) -> Iterator[LogChunk]:
        """Yield chunks of at most ``size`` samples (see :class:`iacli.logs.LogReader`)."""
        import pandas as pd

        if self._used:
            raise RuntimeError("chunks() may be called once")
        self._used = True
        n = len(self.spec.joints)
        hyg = Hygiene(self.report, n, size, self.spec.gap_factor, self.plan.desired)
        usecols = self._usecols()
        line0 = self.comments + 2  # file line of the first data row
        dtypes = {c: str for c in usecols if c.startswith("field.name")}
        with self.path.open("rb") as raw:
            self._raw = raw
            src = io.BufferedReader(_Head(raw, self.limit))
            try:
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always", pd.errors.ParserWarning)
                    reader = pd.read_csv(src, skiprows=self.comments, usecols=usecols,
                                         chunksize=_ROWS, index_col=False, dtype=dtypes,
                                         on_bad_lines="warn", encoding_errors="replace",
                                         low_memory=True)
                    row = 0
                    for df in reader:
                        bad = sum(str(w.message).count("Skipping line") for w in caught)
                        if bad:
                            self.report.skip("malformed row (field count)", bad)
                            caught.clear()
                        block = self._block(df, row + line0)
                        row += len(df)
                        if block is not None:
                            yield from hyg.push(block)
                    bad = sum(str(w.message).count("Skipping line") for w in caught)
                    if bad:
                        self.report.skip("malformed row (field count)", bad)
            except pd.errors.EmptyDataError:
                pass
            except (pd.errors.ParserError, ValueError, OSError) as exc:
                raise LogError(f"{self.path}: unreadable CSV ({one_line(exc)})") from None
        yield from hyg.finish()
        if self.report.samples == 0:
            self.report.warnings.append("no usable samples")

    @staticmethod
    def _num(df: Any, col: str | None, rows: int) -> FloatArray:
        import pandas as pd

        if col is None:
            return np.full(rows, np.nan)
        s = df[col]
        if s.dtype.kind not in "fiu":
            s = pd.to_numeric(s, errors="coerce")
        return np.asarray(s.to_numpy(dtype=np.float64, na_value=np.nan), dtype=np.float64)

    def _block(self, df: Any, line: int) -> Block | None:
        rows = len(df)
        if rows == 0:
            return None
        where = np.arange(line, line + rows, dtype=np.int64)
        plan = self.plan
        if plan.layout == "rostopic":
            return self._block_rostopic(df, where)
        t = self._num(df, plan.time, rows)
        if plan.stamp:
            st = self._num(df, plan.stamp, rows)
            t = np.where((st == 0) | ~np.isfinite(st), t, st)
        arrs = {f: np.stack([self._num(df, c, rows) for c in plan.cols[f]], axis=1)
                for f in (*MEASURED, *plan.desired)}
        if plan.layout == "plotjuggler":
            empty = np.isnan(arrs["position"]).all(axis=1)
            if empty.any():
                keep = ~empty
                self.report.skip("row without this topic's values", int(empty.sum()))
                t, where = t[keep], where[keep]
                arrs = {f: a[keep] for f, a in arrs.items()}
        des = {f: arrs[f] for f in plan.desired} if plan.desired else None
        return Block(t, arrs["position"], arrs["velocity"], arrs["effort"], where, des)

    def _block_rostopic(self, df: Any, where: Any) -> Block | None:
        plan, spec = self.plan, self.spec
        rows = len(df)
        n = len(spec.joints)
        k = plan.ros_k
        t_log = df["%time"].to_numpy()
        if plan.stamp and self.report.time_source == "header":
            st = df[plan.stamp].to_numpy()
            t_ns = np.where(st == 0, t_log, st)
            zero = int((st == 0).sum())
            if zero:
                self.report.warnings.append(f"{zero} rows have a zero header stamp: used "
                                            "%time")
        else:
            t_ns = t_log
        t = seconds(t_ns) if t_ns.dtype.kind in "iu" else \
            np.asarray(t_ns, dtype=np.float64) * 1e-9
        names = df[[f"field.name{i}" for i in range(k)]].fillna("").to_numpy(dtype=object)
        vals = {f: np.stack([self._num(df, c, rows) for c in plan.cols[f]], axis=1)
                for f in MEASURED}
        out = {f: np.full((rows, n), np.nan) for f in MEASURED}
        ok = np.zeros(rows, dtype=bool)
        index = {j: i for i, j in enumerate(spec.joints)}
        remaining = np.arange(rows)
        extra: set[str] = set()
        while remaining.size:
            key = names[remaining[0]]
            same = (names[remaining] == key).all(axis=1)
            sel, remaining = remaining[same], remaining[~same]
            pos_of = {}
            for i, nm in enumerate(key):
                if nm and nm not in pos_of:
                    pos_of[nm] = i
            extra.update(nm for nm in pos_of if nm not in index)
            missing = [j for j in spec.joints if j not in pos_of]
            if missing:
                r0 = int(sel[0])
                self.report.skip("missing joints", len(sel), (float(t[r0]), int(where[r0])))
                continue
            src = np.array([pos_of[j] for j in spec.joints])
            for f in MEASURED:
                out[f][sel] = vals[f][sel][:, src]
            ok[sel] = True
        if extra:
            msg = "ignored joints not in the configuration: " + ", ".join(sorted(extra))
            if msg not in self.report.warnings:
                self.report.warnings.append(msg)
        if not ok.any():
            return None
        return Block(t[ok], out["position"][ok], out["velocity"][ok], out["effort"][ok],
                     where[ok])
