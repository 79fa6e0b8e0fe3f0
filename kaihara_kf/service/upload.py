"""Receiving a multipart upload: streamed, counted, bounded, into memory.

The body is parsed as it arrives (python-multipart's push parser), counting bytes, so
an oversized body is refused with 413 after at most one chunk past the limit. The
files stay bytes: no server path is ever named after a client's file.
"""

from __future__ import annotations

import asyncio
import os
import re
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

from .apierror import ApiError

if TYPE_CHECKING:
    from python_multipart.multipart import MultipartCallbacks

__all__ = ["Upload", "UploadedFile", "read_upload", "check_files", "safe_filename"]

#: Longest accepted value of a plain (non-file) form field, in bytes.
MAX_FIELD_BYTES = 256
MAX_PARTS = 32
FILENAME_MAX = 128
FILE_FIELDS = ("motion", "skeleton")


@dataclass(frozen=True)
class UploadedFile:
    """One uploaded file: the client's (sanitised) name and its bytes."""

    filename: str
    data: bytes

    @property
    def suffix(self) -> str:
        return os.path.splitext(self.filename)[1].lower()


@dataclass(frozen=True)
class Upload:
    """The parsed body: files by field name, text fields by name."""

    files: dict[str, UploadedFile]
    fields: dict[str, str]


@dataclass
class _Part:
    name: str = ""
    filename: str | None = None
    data: bytearray = field(default_factory=bytearray)
    headers: list = field(default_factory=list)


def safe_filename(raw: str) -> str:
    """The client's file name as shown back in messages: last path part, printable, short."""
    base = re.split(r"[\\/]", raw)[-1]
    base = "".join(ch for ch in base if ch.isprintable())
    return base[-FILENAME_MAX:]


class _Collector:
    """python-multipart callbacks filling files and fields, with the per-part limits."""

    def __init__(self):
        self.files: dict[str, UploadedFile] = {}
        self.fields: dict[str, str] = {}
        self.part: _Part | None = None
        self.parts = 0
        self._hname = self._hvalue = b""

    @property
    def current(self) -> _Part:
        if self.part is None:  # the parser calls the part callbacks only between a part's begin and end
            raise ApiError(400, "bad_multipart", "multipart data outside a part")
        return self.part

    def callbacks(self) -> MultipartCallbacks:
        return cast("MultipartCallbacks", {name: getattr(self, name) for name in (
            "on_part_begin", "on_header_field", "on_header_value", "on_header_end",
            "on_headers_finished", "on_part_data", "on_part_end")})

    def on_part_begin(self):
        self.parts += 1
        if self.parts > MAX_PARTS:
            raise ApiError(400, "bad_multipart", f"more than {MAX_PARTS} parts in the upload")
        self.part = _Part()

    def on_header_field(self, data, start, end):
        self._hname += data[start:end]

    def on_header_value(self, data, start, end):
        self._hvalue += data[start:end]

    def on_header_end(self):
        self.current.headers.append((self._hname.lower(), self._hvalue))
        self._hname = self._hvalue = b""

    def on_headers_finished(self):
        from python_multipart.multipart import parse_options_header

        part = self.current
        disposition = next((v for k, v in part.headers if k == b"content-disposition"), b"")
        _, opts = parse_options_header(disposition)
        if b"name" not in opts:
            raise ApiError(400, "bad_multipart", "a multipart part has no Content-Disposition name")
        part.name = opts[b"name"].decode("utf-8", "replace")
        if part.name in self.files or part.name in self.fields:
            raise ApiError(422, "duplicate_field", f"the field '{part.name[:40]}' is sent twice")
        if part.name in FILE_FIELDS:
            raw = opts.get(b"filename")
            part.filename = safe_filename(raw.decode("utf-8", "replace")) if raw is not None else ""
        elif b"filename" in opts:
            raise ApiError(422, "unknown_field",
                           f"the file field '{part.name[:40]}' is not accepted; send 'motion' and 'skeleton'")

    def on_part_data(self, data, start, end):
        part = self.current
        part.data += data[start:end]
        if part.filename is None and len(part.data) > MAX_FIELD_BYTES:
            raise ApiError(422, "invalid_option",
                           f"the field '{part.name[:40]}' is longer than {MAX_FIELD_BYTES} bytes")

    def on_part_end(self):
        part = self.current
        if part.filename is not None:
            self.files[part.name] = UploadedFile(part.filename, bytes(part.data))
        else:
            try:
                self.fields[part.name] = part.data.decode("utf-8").strip()
            except UnicodeDecodeError:
                raise ApiError(422, "invalid_option", f"the field '{part.name[:40]}' is not UTF-8 text") from None
        self.part = None


async def read_upload(request, max_bytes: int, timeout_s: float) -> Upload:
    """Stream the multipart body of ``request`` (a Starlette request) into an :class:`Upload`."""
    from python_multipart.exceptions import FormParserError
    from python_multipart.multipart import MultipartParser, parse_options_header
    from starlette.requests import ClientDisconnect

    def too_large():
        return ApiError(413, "upload_too_large",
                        f"the upload is larger than this server's limit of {max_bytes / 1048576:g} MB")

    length = request.headers.get("content-length")
    if length is not None and length.isdigit() and int(length) > max_bytes:
        raise too_large()
    ctype, params = parse_options_header(request.headers.get("content-type", ""))
    if ctype != b"multipart/form-data":
        raise ApiError(415, "unsupported_media_type",
                       "send multipart/form-data with the motion file in the field 'motion' "
                       "(and the .asf in 'skeleton' for .amc)")
    boundary = params.get(b"boundary")
    if not boundary:
        raise ApiError(400, "bad_multipart", "the multipart Content-Type has no boundary")
    sink = _Collector()
    try:
        parser = MultipartParser(boundary, sink.callbacks(), max_header_count=16, max_header_size=4096)
    except (FormParserError, ValueError) as exc:
        raise ApiError(400, "bad_multipart", f"malformed multipart body: {exc}") from None
    total = 0
    try:
        async with asyncio.timeout(timeout_s):
            async for chunk in request.stream():
                total += len(chunk)
                if total > max_bytes:
                    raise too_large()
                if chunk:
                    parser.write(chunk)
        parser.finalize()
    except FormParserError as exc:
        raise ApiError(400, "bad_multipart", f"malformed multipart body: {exc}") from None
    except ClientDisconnect:
        raise ApiError(400, "client_disconnected", "the client went away during the upload") from None
    except TimeoutError:
        raise ApiError(408, "upload_timeout", f"the upload did not arrive within {timeout_s:g} s") from None
    if sink.part is not None or (total and not (sink.files or sink.fields)):
        raise ApiError(400, "bad_multipart", "the multipart body ends before its closing boundary")
    return Upload(sink.files, sink.fields)


def check_files(files: dict[str, UploadedFile]) -> tuple[UploadedFile, UploadedFile | None]:
    """The motion and (for formats that need one) skeleton upload, by :data:`kaihara_kf.io.FORMATS`."""
    from ..io import FORMATS, MOTION_SUFFIXES

    motion = files.get("motion")
    if motion is None:
        raise ApiError(422, "missing_field", f"no field 'motion': upload the motion file "
                                             f"({' or '.join(MOTION_SUFFIXES)}) as the multipart field 'motion'")
    fmt = FORMATS.get(motion.suffix)
    if fmt is None:
        raise ApiError(422, "unknown_format",
                       f"motion: file name '{motion.filename[:60]}' does not end in a known motion "
                       f"suffix ({', '.join(MOTION_SUFFIXES)}); name the upload after its format")
    skeleton = files.get("skeleton")
    if fmt.needs_skeleton and skeleton is None:
        raise ApiError(422, "missing_field", f"{motion.filename}: this {fmt.suffix} motion needs its skeleton: "
                                             f"upload the {fmt.skeleton_suffix} as the field 'skeleton'")
    if not fmt.needs_skeleton and skeleton is not None:
        raise ApiError(422, "unknown_field", f"{motion.filename}: this {fmt.suffix} file carries its own skeleton; "
                                             "send no 'skeleton' field")
    if skeleton is not None and skeleton.suffix != fmt.skeleton_suffix:
        raise ApiError(422, "unknown_format", f"skeleton: file name '{skeleton.filename[:60]}' does not end in "
                                              f"{fmt.skeleton_suffix}")
    return motion, skeleton
