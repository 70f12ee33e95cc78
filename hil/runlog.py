"""The run log: every tick of a run, one JSON object per line, flushed as it is written.

A file of JSON lines (``*.log.jsonl``). Each line has ``"kind"``:

- ``header`` (first line): ``wall_time`` (ISO 8601, the only wall-clock time), ``joint_names``,
  ``observation_names``, ``action_names``, ``rate_hz``, the policy, backend, tracker and
  options of the run;
- ``tick``: ``t`` s since the run started (monotonic), ``obs`` (N_OBS,) the observation the
  policy saw, ``action`` (7,) its raw action, ``target`` (n,) rad its joint targets,
  ``desired`` (n,) rad after the servo-profile rate limit, ``command`` (n,) rad what the
  limiter let through and the backend was sent, ``q`` (n,) rad and ``qd`` (n,) rad/s the
  measured state, ``faults`` (n,) 0/1, ``limited``/``non_finite``/``blind`` (n,) 0/1 the
  limiter's flags, ``sphere`` the estimate the policy saw (``{"p": [3], "v": [3], "r"}``)
  or null, ``samples`` tracker samples accepted this tick and ``tracker`` those samples
  (``[{"t", "p": [3], "r"}, ...]``: arrival s since the start, position m, radius m or
  null), ``compute_s`` s the tick's work without the bus, ``overrun`` 0/1, ``guarded`` 0/1
  the balance guard held the body (``sim.balance_guard``; absent in older logs);
- ``event``: ``name`` (``ramp``, ``throw``, ``outcome``, ``fault``, ``exit``...) and its fields;
- ``summary`` (last line of a run that ended, however it ended): the end-of-run figures.

Non-finite numbers appear as ``NaN``/``Infinity`` (Python's ``json`` reads them back).
Every line goes to the operating system whole when written, so a crash, Ctrl-C or
SIGTERM loses nothing already logged. ``read_log`` reads a file back as records,
``read_run`` as arrays (``hil plot``, ``hil replay``).

A write that fails (a full disk, a vanished drive) cuts the file back to its last whole
line and raises ``RunLogError``: the log stays parseable to its last line and the run
stops (``hil run`` exits 4). Long runs rotate: when a file would pass ``max_bytes`` it is
renamed ``FILE.1`` (older parts shift to ``.2`` ... up to ``keep``, the oldest is deleted)
and a new ``FILE`` starts with the header again (``"part"`` counts from 0), so each part
reads on its own.
"""

from __future__ import annotations

import contextlib
import datetime
import json
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, BinaryIO, Protocol

import numpy as np


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, dict):
        return {k: _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


DEFAULT_MAX_BYTES = 256 * 2**20
"""A log file rotates before it passes this size, bytes (about an hour at 50 Hz)."""
DEFAULT_KEEP = 3
"""Rotated parts kept beside the current file."""


class RunLogError(OSError):
    """The run log could not be written; the message names the file, the cause, the fix."""


class Opener(Protocol):
    """Opens a log file for writing, binary (``open(path, "wb")`` by default)."""

    def __call__(self, path: Path) -> BinaryIO: ...


def _open(path: Path) -> BinaryIO:
    return open(path, "wb", buffering=0)


class RunLog:
    """Writes the run log to ``path`` (see the module docstring); a context manager.

    ``max_bytes``: rotate before a file passes this size (None: never). ``keep``: rotated
    parts kept. ``opener`` opens each file (tests pass one that fails like a full disk).
    ``lines``: lines written, all parts; ``failed``: the error that stopped the log.
    """

    def __init__(self, path: Path, header: dict[str, Any],
                 max_bytes: int | None = DEFAULT_MAX_BYTES, keep: int = DEFAULT_KEEP,
                 opener: Opener = _open) -> None:
        self.path = Path(path)
        self.max_bytes = max_bytes
        self.keep = keep
        self._opener = opener
        self._header = {"kind": "header", "wall_time":
                        datetime.datetime.now(datetime.UTC).isoformat(), **header}
        self.lines = 0
        self.part = 0
        self.failed: RunLogError | None = None
        self._size = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file: BinaryIO = opener(self.path)
        except OSError as exc:
            raise RunLogError(f"run log {self.path}: cannot write: {exc.strerror or exc}; "
                              "choose another --log path") from exc
        self._write_line(self._encode({**self._header, "part": 0}))

    def __enter__(self) -> RunLog:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    @staticmethod
    def _encode(record: dict[str, Any]) -> bytes:
        return (json.dumps(_plain(record)) + "\n").encode()

    def _write(self, record: dict[str, Any]) -> None:
        if self._file.closed or self.failed is not None:
            return
        line = self._encode(record)
        if self.max_bytes is not None and self._size + len(line) > self.max_bytes:
            self._rotate()
        self._write_line(line)

    def _write_line(self, line: bytes) -> None:
        """Write ``line`` whole or not at all; RunLogError (file cut back) if it fails."""
        try:
            done = 0
            while done < len(line):  # a raw write may take part of it (then fail)
                done += self._file.write(line[done:]) or 0
        except OSError as exc:
            self.failed = RunLogError(
                f"run log {self.path}: write failed after {self.lines} lines "
                f"({exc.strerror or exc}); free space on its drive or choose another "
                "--log path (the file ends at its last whole line)")
            # The drive may be gone too: read_log still stops at a cut last line.
            with contextlib.suppress(OSError):
                self._file.truncate(self._size)
            raise self.failed from exc
        self._size += len(line)
        self.lines += 1

    def _rotate(self) -> None:
        """Move the current file to ``FILE.1`` (shifting older parts) and start a new one."""
        self._file.close()
        parts = [self.path.with_name(f"{self.path.name}.{k}") for k in range(self.keep + 1)]
        parts[0] = self.path
        try:
            parts[-1].unlink(missing_ok=True)
            for older, newer in zip(reversed(parts[1:]), reversed(parts[:-1]), strict=True):
                if newer.exists():
                    newer.rename(older)
            self._file = self._opener(self.path)
        except OSError as exc:
            self.failed = RunLogError(f"run log {self.path}: cannot rotate: "
                                      f"{exc.strerror or exc}; free space on its drive")
            raise self.failed from exc
        self._size = 0
        self.part += 1
        self._write_line(self._encode({**self._header, "part": self.part}))

    def tick(self, record: dict[str, Any]) -> None:
        """Append one tick's record (fields: module docstring)."""
        self._write({"kind": "tick", **record})

    def event(self, name: str, **fields: Any) -> None:
        """Append an event ``name`` with ``fields``."""
        self._write({"kind": "event", "name": name, **fields})

    def summary(self, fields: dict[str, Any]) -> None:
        """Append the end-of-run summary."""
        self._write({"kind": "summary", **fields})

    def close(self) -> None:
        """Close the file (idempotent)."""
        self._file.close()


def read_log(path: Path) -> list[dict[str, Any]]:
    """Return the records of a run log in order; a cut-off last line is left out."""
    records = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a line cut off mid-write by a kill -9
    return records


class RunLogReadError(ValueError):
    """A file is not a readable run log; the message names the file, the line and the field."""


@dataclass(frozen=True)
class RunRecord:
    """A run log read back as arrays, one row per tick in order (see the module docstring).

    ``t`` (n,) s since the start; ``q``, ``command``, ``target``, ``desired`` (n, n_joints)
    rad; ``qd`` (n, n_joints) rad/s; ``limited``, ``non_finite``, ``blind``, ``faults``
    (n, n_joints) bool; ``sphere_p`` (n, 3) m and ``sphere_r`` (n,) m, the estimate the
    policy saw, NaN in ticks without one; ``samples`` (n,) tracker samples accepted;
    ``compute_s`` (n,) s; ``overrun`` (n,) bool; ``com_margin`` (n,) m the centre of mass's
    margin inside the support polygon as the policy saw it (NaN in a log whose header names
    no such observation); ``guarded`` (n,) bool the balance guard held the body (False in
    a log written before the guard). Every tracker sample of the run, in
    arrival order: ``tracker_t`` (m,) s its arrival since the start and ``tracker_p``
    (m, 3) m its position (none in a log written before samples were logged). ``events``
    in order; ``summary`` None for a run that did not end (a kill).
    """

    path: Path
    header: dict[str, Any]
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    command: np.ndarray
    target: np.ndarray
    desired: np.ndarray
    limited: np.ndarray
    non_finite: np.ndarray
    blind: np.ndarray
    faults: np.ndarray
    sphere_p: np.ndarray
    sphere_r: np.ndarray
    samples: np.ndarray
    compute_s: np.ndarray
    overrun: np.ndarray
    com_margin: np.ndarray
    guarded: np.ndarray
    tracker_t: np.ndarray
    tracker_p: np.ndarray
    events: tuple[dict[str, Any], ...]
    summary: dict[str, Any] | None

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Return the joint names of the run, in the order of the joint columns."""
        return tuple(self.header["joint_names"])

    @property
    def period_s(self) -> float:
        """Return the control period the run aimed at, s."""
        return 1.0 / float(self.header["rate_hz"])

    @property
    def tracker_latency_s(self) -> float:
        """Return the capture-to-arrival latency the run's estimator compensated, s (0 for
        a header without the runtime config)."""
        return float(self.header.get("config", {}).get("estimator", {}).get("latency_s", 0.0))

    def check_joints(self, joint_names: tuple[str, ...], description: str) -> None:
        """Raise RunLogReadError unless the run's joints are ``joint_names`` (``description``'s)."""
        if self.joint_names != tuple(joint_names):
            raise RunLogReadError(f"{self.path}: the log's joints ({', '.join(self.joint_names)}) "
                              f"are not those of description {description!r}; pass the "
                              "description the run used (--description)")


_JOINT_FIELDS = ("q", "qd", "command", "target", "desired")
_FLAG_FIELDS = ("limited", "non_finite", "blind", "faults")


def read_run(path: Path) -> RunRecord:
    """Read the run log at ``path`` into a RunRecord; RunLogReadError names what is wrong."""
    path = Path(path)
    try:
        records = read_log(path)
    except (OSError, UnicodeDecodeError) as exc:
        raise RunLogReadError(f"{path}: cannot read the run log: {exc}") from None
    if not all(isinstance(r, dict) for r in records):
        raise RunLogReadError(f"{path}: not a run log (a line is not a JSON object); give a "
                          "*.log.jsonl that `hil run` wrote")
    if not records or records[0].get("kind") != "header":
        raise RunLogReadError(f"{path}: not a run log (its first line is no header); give a "
                          "*.log.jsonl that `hil run` wrote")
    header = records[0]
    for name, kind in (("joint_names", list), ("rate_hz", float | int)):
        if not isinstance(header.get(name), kind):
            raise RunLogReadError(f"{path}: the header has no {name}; is it a log of this version "
                              "of `hil run`?")
    ticks = [r for r in records if r.get("kind") == "tick"]
    if not ticks:
        raise RunLogReadError(f"{path}: the run log has no ticks (the run stopped before its "
                          "policy phase)")
    n_joints = len(header["joint_names"])
    columns: dict[str, Any] = {}
    try:
        for name in _JOINT_FIELDS:
            columns[name] = np.array([r[name] for r in ticks], dtype=float).reshape(
                len(ticks), n_joints)
        for name in _FLAG_FIELDS:
            columns[name] = np.array([r[name] for r in ticks], dtype=bool).reshape(
                len(ticks), n_joints)
        for name in ("t", "compute_s"):
            columns[name] = np.array([r[name] for r in ticks], dtype=float)
        columns["samples"] = np.array([r["samples"] for r in ticks], dtype=int)
        columns["overrun"] = np.array([r["overrun"] for r in ticks], dtype=bool)
        names = header.get("observation_names") or ()
        margin = names.index("com_margin") if "com_margin" in names else None
        columns["com_margin"] = np.array(
            [r["obs"][margin] if margin is not None else np.nan for r in ticks], dtype=float)
        columns["guarded"] = np.array([r.get("guarded", 0) for r in ticks], dtype=bool)
        spheres = [r["sphere"] for r in ticks]
        columns["sphere_p"] = np.array([s["p"] if s else [np.nan] * 3 for s in spheres],
                                       dtype=float).reshape(len(ticks), 3)
        columns["sphere_r"] = np.array([s["r"] if s else np.nan for s in spheres], dtype=float)
        samples = [s for r in ticks for s in r.get("tracker", ())]
        columns["tracker_t"] = np.array([s["t"] for s in samples], dtype=float)
        columns["tracker_p"] = np.array([s["p"] for s in samples], dtype=float).reshape(
            len(samples), 3)
    except KeyError as exc:
        raise RunLogReadError(f"{path}: a tick has no field {exc.args[0]!r}; is it a log of "
                          "this version of `hil run`?") from None
    except (TypeError, ValueError) as exc:
        raise RunLogReadError(f"{path}: a tick's fields do not fit the header's "
                          f"{n_joints} joints: {exc}") from None
    summary = records[-1] if records[-1].get("kind") == "summary" else None
    events = tuple(r for r in records if r.get("kind") == "event")
    return RunRecord(path=path, header=header, events=events, summary=summary, **columns)
