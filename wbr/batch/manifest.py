"""``OUTDIR/manifest.jsonl``: one JSON record per clip × robot × run, appended and fsynced.

The batch process is the manifest's only writer. Each record is one ``write`` of one line
followed by ``fsync``, so after a crash every record but possibly the last is whole; a torn
last line (no newline, or not JSON) is ignored when read and cut off before the next append.
The latest record of an output (``ClipRecord.output``) is its current state.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wbr.io.json_values import json_finite

log = logging.getLogger(__name__)

MANIFEST_NAME = "manifest.jsonl"
#: Version of the record layout, stored in every record.
SCHEMA_VERSION = 1

#: Record statuses: solved in this run, reused from an earlier run, or failed.
OK, SKIPPED, FAILED = "ok", "skipped", "failed"
#: Why a clip failed: it raised, ran past the timeout, ran out of memory, or its worker died.
ERROR_KINDS = ("exception", "timeout", "out_of_memory", "worker_died")


@dataclass(frozen=True)
class ClipRecord:
    """One clip solved (or not) for one robot; one line of the manifest.

    Attributes:
        status: "ok", "skipped" (a valid output from an earlier run, reused) or "failed".
        robot: robot name (the output folder below OUTDIR).
        input: absolute path of the clip file.
        input_rel: the clip's path below the inputs' common root (POSIX separators).
        input_sha256: SHA-256 (hex) of the clip file's bytes; None when it could not be read.
        output: the output's path relative to OUTDIR (``<robot>/<input_rel with the format's suffix>``);
            the key of the record.
        output_sha256: SHA-256 (hex) of the output file; None unless status is ok or skipped.
        options: the solve options (``SolveOptions.as_dict()``).
        options_sha256: ``SolveOptions.fingerprint()``.
        wbr_version: version of wbr that made the record.
        error: the failure's message (None unless failed).
        error_kind: one of ``ERROR_KINDS`` (None unless failed).
        error_type: the exception's class name, when the clip raised.
        timings_s: seconds per stage: "load" (hash and import), "prior", "solve" (per-frame QP),
            "refine", "write", "metrics", and "total" (the task, end to end).
        frames: number of frames of the output trajectory.
        fps: its frame rate (frames per second).
        metrics: ``wbr.metrics.evaluate`` of the output against the clip (name -> value, units in
            ``wbr.metrics.spec``; None for a metric that does not apply).
        metrics_error: why the metrics are missing, when computing them raised.
        relaxations: constraint name -> number of frames on which the solver relaxed it.
        worker: which worker ran the task ("<host> pid <pid>").
        peak_rss_mb: the worker's peak resident memory (MiB) when the task ended.
        run_id: the batch run that wrote this record.
        solved_run_id: the run that solved the output (its own ``run_id`` unless skipped).
        time_utc: when the record was written (ISO 8601, UTC).
        schema: ``SCHEMA_VERSION``.
    """

    status: str
    robot: str
    input: str
    input_rel: str
    output: str
    options: Mapping[str, Any]
    options_sha256: str
    wbr_version: str
    input_sha256: str | None = None
    output_sha256: str | None = None
    error: str | None = None
    error_kind: str | None = None
    error_type: str | None = None
    timings_s: Mapping[str, float] = field(default_factory=dict)
    frames: int | None = None
    fps: float | None = None
    metrics: Mapping[str, float | None] = field(default_factory=dict)
    metrics_error: str | None = None
    relaxations: Mapping[str, int] = field(default_factory=dict)
    worker: str = ""
    peak_rss_mb: float | None = None
    run_id: str = ""
    solved_run_id: str = ""
    time_utc: str = ""
    schema: int = SCHEMA_VERSION

    def to_json(self) -> str:
        """The record as one line of JSON (no newline; NaN and infinities written as null)."""
        return json.dumps(json_finite(dataclasses.asdict(self)), allow_nan=False, ensure_ascii=False)

    @classmethod
    def from_json(cls, line: str) -> ClipRecord:
        """Parse one manifest line.

        Raises:
            ValueError: not JSON, or a required field is missing.
            TypeError: not a JSON object.
        """
        data = json.loads(line)
        if not isinstance(data, dict):
            raise TypeError(f"a manifest record is a JSON object, found {type(data).__name__}")
        return cls.from_dict(data)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ClipRecord:
        """A record from its fields (those of a newer layout ignored).

        Raises:
            ValueError: a required field is missing.
        """
        names = {f.name for f in dataclasses.fields(cls)}
        try:
            return cls(**{k: v for k, v in data.items() if k in names})
        except TypeError as exc:
            raise ValueError(f"not a manifest record ({exc})") from exc



def read_manifest(path: str | os.PathLike[str]) -> list[ClipRecord]:
    """Every whole record of the manifest at ``path``, in order ([] when there is none).

    A torn last line (a crash mid-append) is ignored; an unreadable line elsewhere is skipped
    with a warning naming its line number.
    """
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        return []
    lines = data.split(b"\n")
    torn = lines.pop()  # after the last newline: empty unless the last append was cut short
    if torn.strip():
        log.warning("%s: ignoring a torn last line (%d bytes; the batch was stopped mid-write)", p, len(torn))
    records = []
    for number, raw in enumerate(lines, start=1):
        if not raw.strip():
            continue
        try:
            records.append(ClipRecord.from_json(raw.decode("utf-8")))
        except (UnicodeDecodeError, ValueError, TypeError) as exc:
            log.warning("%s: line %d is not a manifest record, skipped (%s)", p, number, exc)
    return records


def latest_by_output(records: Iterable[ClipRecord]) -> dict[str, ClipRecord]:
    """Output path (relative to OUTDIR) -> its latest record."""
    latest: dict[str, ClipRecord] = {}
    for record in records:
        latest[record.output] = record
    return latest


class ManifestWriter:
    """Appends records to a manifest, each one line made durable (``fsync``) before returning.

    Opening cuts off a torn last line so the next record starts on a line of its own. Only one
    writer may hold a manifest at a time (the batch holds ``OUTDIR``'s lock).
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_APPEND, 0o666)
        self._cut_torn_tail()

    def _cut_torn_tail(self) -> None:
        size = os.fstat(self._fd).st_size
        if size == 0:
            return
        with open(self.path, "rb") as fh:
            data = fh.read()
        keep = data.rfind(b"\n") + 1
        if keep < size:
            log.warning("%s: cutting off a torn last line (%d bytes)", self.path, size - keep)
            os.ftruncate(self._fd, keep)
            os.fsync(self._fd)

    def append(self, record: ClipRecord) -> None:
        """Write ``record`` as one line and fsync it."""
        self.append_many([record])

    def append_many(self, records: Iterable[ClipRecord]) -> None:
        """Write ``records``, one line each, with one fsync (a crash can tear only the last line)."""
        data = "".join(r.to_json() + "\n" for r in records).encode("utf-8")
        written = 0
        while written < len(data):  # a short write (signal, full disk) continues where it stopped
            written += os.write(self._fd, data[written:])
        os.fsync(self._fd)

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> ManifestWriter:  # noqa: PYI034 - Self needs Python 3.11
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
