"""The manifest (``OUT/manifest.jsonl``), its journal, and the record of one clip.

``manifest.jsonl`` holds one JSON object per clip, in SRC order, rewritten
atomically at the end of every run. While a run goes, each finished clip is
appended to ``OUT/.manifest-journal.jsonl`` (and fsynced) right after its files,
so a killed run loses only the clips in flight. Reading either tolerates a torn
last line and unknown fields.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

from ..errors import OutputError
from ..io.fsutil import atomic_write_text

__all__ = ["MANIFEST", "JOURNAL", "ManifestRecord", "read_records", "read_records_text", "previous_records",
           "write_manifest",
           "Journal", "STATUSES"]

MANIFEST = "manifest.jsonl"
JOURNAL = ".manifest-journal.jsonl"
STATUSES = ("ok", "skipped", "failed")


@dataclass(frozen=True)
class ManifestRecord:
    """One clip's line in ``manifest.jsonl``.

    source : path relative to SRC ('/'-separated).
    skeleton : the skeleton used, relative to SRC (or absolute when outside it), or None.
    hash : sha256 of motion bytes, skeleton bytes and options (see :func:`kaihara_kf.archive.clip_hash`).
    status : 'ok' (rendered this run) | 'skipped' (up to date) | 'failed'.
    error : the one-line message of a failure, else None.
    error_kind : the failure's outcome: an error class's ``outcome`` (``malformed_file``,
        ``invalid_input``, ``render_unavailable`` ...) or the archive's own ``crash``,
        ``timeout``, ``unwritable_output``, ``unreadable``, ``version_mismatch``, ``out_of_memory``,
        ``no_workers``, ``internal_error``.
    retry : whether the next run tries a failed clip again with unchanged inputs.
    clip, frames, fps, duration_s, keyframes, warnings : from the clip's sidecar.
    outputs : {'sheet', 'json', 'thumb'} -> path relative to OUT (only when complete).
    seconds, cpu_seconds : the worker's wall and CPU time for the clip.
    worker : 'host:pid' of the worker process.
    options : the reader/selection options that applied (command line and kaihara.toml).
    settings : the kaihara.toml files that applied, relative to SRC, farthest first.
    timeout_s : the per-clip time limit the clip ran under.
    content : the clip's tags, measures and descriptor (:func:`kaihara_kf.content.content_report`),
        as in its sidecar; empty for a failed clip and in manifests written before tags existed.
    """

    source: str
    skeleton: str | None = None
    hash: str | None = None
    status: str = "failed"
    error: str | None = None
    error_kind: str | None = None
    clip: str | None = None
    frames: int | None = None
    fps: float | None = None
    duration_s: float | None = None
    keyframes: tuple[int, ...] = ()
    outputs: dict = field(default_factory=dict)
    seconds: float | None = None
    cpu_seconds: float | None = None
    worker: str | None = None
    warnings: tuple[str, ...] = ()
    # added with the archive package
    retry: bool | None = None
    options: dict = field(default_factory=dict)
    settings: tuple[str, ...] = ()
    timeout_s: float | None = None
    # added with content tags and search
    content: dict = field(default_factory=dict)

    __hash__ = None  # type: ignore[assignment]  # holds dicts: unhashable, as a dataclass with eq is

    def to_dict(self) -> dict:
        d = asdict(self)
        d["keyframes"] = list(self.keyframes)
        d["warnings"] = list(self.warnings)
        d["settings"] = list(self.settings)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict())

    @classmethod
    def from_dict(cls, d: dict) -> "ManifestRecord":
        """A record from a manifest line (older lines lack the newer fields)."""
        known = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in known}
        for k in ("keyframes", "warnings", "settings"):
            if isinstance(kw.get(k), list):
                kw[k] = tuple(kw[k])
            elif k in kw:
                kw[k] = ()
        for k in ("outputs", "options", "content"):
            if not isinstance(kw.get(k, {}), dict):
                kw[k] = {}
        if kw.get("status") not in STATUSES:
            kw["status"] = "failed"
        return cls(**kw)

    def carried(self) -> "ManifestRecord":
        """This record for a run that found the clip up to date."""
        return replace(self, status="skipped" if self.status in ("ok", "skipped") else self.status, seconds=0.0)

    @property
    def retries(self) -> bool:
        """Whether a failed clip is tried again when its inputs have not changed."""
        if self.retry is not None:
            return bool(self.retry)
        return self.error_kind != "input"  # manifests written before ``retry`` existed


def read_records(path: Path) -> list[ManifestRecord]:
    """Records of a JSONL file; a torn last line (killed writer) and foreign lines are ignored."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return []
    return read_records_text(text)


def read_records_text(text: str) -> list[ManifestRecord]:
    """:func:`read_records` of JSONL text already read (OUT in object storage)."""
    out = []
    for line in text.splitlines():
        try:
            rec = json.loads(line)
        except ValueError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("source"), str):
            try:
                out.append(ManifestRecord.from_dict(rec))
            except (TypeError, ValueError):
                continue
    return out


def previous_records(out: Path) -> dict[str, ManifestRecord]:
    """The last run's record per source: the manifest, then the journal of a killed run (later wins)."""
    prev = {}
    for rec in read_records(out / MANIFEST) + read_records(out / JOURNAL):
        prev[rec.source] = rec
    return prev


def write_manifest(out: Path, records) -> Path:
    path = out / MANIFEST
    atomic_write_text(path, "".join(r.to_json() + "\n" for r in records))
    return path


class Journal:
    """Append-only, fsynced per record: what a killed run had finished.

    Each record is one ``os.write`` on an ``O_APPEND`` descriptor, so nothing is
    buffered: a write the disk refuses (full, over the file-size limit) fails that
    record only, and closing never fails. After a refused or short write the next
    record starts on a new line, so one torn line costs one record.
    """

    def __init__(self, out: Path):
        self.path = out / JOURNAL
        self.fd: int | None = None
        self.torn = False

    def __enter__(self) -> "Journal":
        flags = os.O_WRONLY | os.O_CREAT | os.O_APPEND | getattr(os, "O_CLOEXEC", 0)
        try:
            self.fd = os.open(self.path, flags, 0o644)
        except OSError as exc:
            raise OutputError(self.path, exc.strerror or str(exc)) from None
        return self

    def append(self, rec: ManifestRecord) -> str | None:
        """Journal one record; returns the error (one line) when it could not be written.

        A full disk must not stop the run: the record is still in the final manifest,
        only a killed run would redo the clip.
        """
        if self.fd is None:
            return f"cannot write {self.path}: the journal is not open"
        data = (("\n" if self.torn else "") + rec.to_json() + "\n").encode("utf-8")
        try:
            written = os.write(self.fd, data)
            if written == len(data):
                os.fsync(self.fd)
                self.torn = False
                return None
            self.torn = True
            return f"cannot write {self.path}: short write ({written} of {len(data)} bytes)"
        except OSError as exc:
            self.torn = True
            return f"cannot write {self.path}: {exc.strerror or exc}"

    def __exit__(self, *exc) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
