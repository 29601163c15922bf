"""Uploads: stream a request body to disk, bounded in size, sniffed before it is accepted.

The body arrives either raw (``application/octet-stream``; the client's file name in ``?filename=``)
or as the multipart field ``file``. Either way it is written chunk by chunk to a ``.part`` file in the
uploads folder (memory stays flat however large it is), refused with 413 as soon as it passes the
limit, and refused with 415 when its first 4096 bytes are not a format ingest reads. The stored
file's name is made by the server (id + an extension chosen from the sniffed kind); the client's
name is kept as text only.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import AsyncIterator

from python_multipart.multipart import MultipartParser, parse_options_header

SNIFF_BYTES = 4096
EXPECTED = "a USGS ASCII DEM, a GeoTIFF or a heightmap image (PNG, JPEG, TIFF, EXR)"
KIND_NAMES = {"usgsdem": "a USGS DEM", "geotiff": "a GeoTIFF", "image": "a heightmap image"}
# What a file name's extension promises; a contradicting sniff is refused (a PNG renamed .dem).
EXTENSION_KINDS = {
    ".dem": {"usgsdem"},
    ".tif": {"geotiff", "image"}, ".tiff": {"geotiff", "image"},
    ".png": {"image"}, ".jpg": {"image"}, ".jpeg": {"image"}, ".exr": {"image"},
    ".pgm": {"image"}, ".hgt": {"image", "geotiff"},
}
MAX_MULTIPART_PARTS = 8
MAX_TEXT_FIELD = 1024
MAX_BOUNDARY = 70


class UploadError(Exception):
    """An upload refused: ``status`` is the HTTP status, the message one line naming the value."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status
        self.message = message


@dataclass(frozen=True)
class Upload:
    """A complete, sniffed upload on disk.

    path: the stored file (server-named). kind: usgsdem | geotiff | image. size: bytes.
    filename: the client's file name (text only, may be None). fields: small multipart text fields.
    """

    path: Path
    kind: str
    size: int
    filename: str | None
    fields: dict[str, str]


def sniff_head(head: bytes) -> str | None:
    """The reader's verdict on a file's first bytes (``ingest.sources.sniff``)."""
    try:
        from ingest.sources import sniff
    except ModuleNotFoundError as exc:  # the reader is part of this package; say so plainly
        raise UploadError(503, f"cannot sniff uploads: {exc}") from None
    return sniff(head[:SNIFF_BYTES])


def extension_for(kind: str, head: bytes) -> str:
    """The stored file's extension, from the sniffed kind and magic bytes (never the client's name)."""
    if kind == "usgsdem":
        return ".dem"
    if kind == "geotiff":
        return ".tif"
    if head.startswith(b"\x89PNG"):
        return ".png"
    if head.startswith(b"\xff\xd8\xff"):
        return ".jpg"
    if head.startswith(b"\x76\x2f\x31\x01"):
        return ".exr"
    if head[:4] in (b"II*\x00", b"MM\x00*"):
        return ".tif"
    if head[:2] in (b"P2", b"P5"):
        return ".pgm"
    return ".img"


def describe_head(head: bytes) -> str:
    """A short, printable description of the first bytes for an error message."""
    if not head:
        return "an empty file"
    if head.startswith(b"PK\x03\x04"):
        return "a zip archive"
    if head.startswith(b"\x1f\x8b"):
        return "a gzip stream"
    if head.startswith(b"\x89PNG"):
        return "a PNG image"
    shown = head[:16]
    return "a file starting with " + " ".join(f"{b:02x}" for b in shown)


def check_kind(kind: str | None, head: bytes, filename: str | None) -> str:
    """The accepted kind, or UploadError(415) naming what was expected and what came."""
    if kind is None:
        raise UploadError(415, f"unsupported file: got {describe_head(head)}; expected {EXPECTED}")
    ext = os.path.splitext(filename or "")[1].lower()
    promised = EXTENSION_KINDS.get(ext)
    if promised is not None and kind not in promised:
        said = " or ".join(sorted(KIND_NAMES[k] for k in promised))
        got = describe_head(head) if head.startswith(b"\x89PNG") else KIND_NAMES[kind]
        raise UploadError(415, f"file name {filename!r} says {said} but its content is {got}")
    return kind


class _Sink:
    """Writes one stream of bytes to ``part``, bounded by ``max_bytes``, sniffing its head."""

    def __init__(self, part: Path, max_bytes: int):
        self.part = part
        self.max_bytes = max_bytes
        self.size = 0
        self.head = bytearray()
        self.kind: str | None = None
        self.sniffed = False
        self.filename: str | None = None
        self._f = open(part, "xb")

    def write(self, data: bytes) -> None:
        if not data:
            return
        self.size += len(data)
        if self.size > self.max_bytes:
            raise UploadError(413, f"upload larger than the limit of {self.max_bytes} bytes")
        if not self.sniffed:
            self.head += data[: SNIFF_BYTES - len(self.head)]
            if len(self.head) >= SNIFF_BYTES:
                self.finish_sniff()
        self._f.write(data)

    def finish_sniff(self) -> None:
        if self.sniffed:
            return
        self.sniffed = True
        if not self.head:
            raise UploadError(400, f"empty upload: expected {EXPECTED}")
        self.kind = check_kind(sniff_head(bytes(self.head)), bytes(self.head), self.filename)

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


async def _raw(body: AsyncIterator[bytes], sink: _Sink) -> dict[str, str]:
    async for chunk in body:
        sink.write(chunk)
    return {}


async def _multipart(body: AsyncIterator[bytes], sink: _Sink, boundary: bytes) -> dict[str, str]:
    """Stream the multipart field ``file`` into ``sink``; keep other (small) fields as text."""
    fields: dict[str, str] = {}
    state = {"headers": {}, "field": b"", "value": b"", "name": None, "is_file": False,
             "parts": 0, "text": bytearray(), "seen_file": False}

    def on_part_begin():
        state["parts"] += 1
        if state["parts"] > MAX_MULTIPART_PARTS:
            raise UploadError(400, f"multipart body has more than {MAX_MULTIPART_PARTS} parts")
        state["headers"], state["name"], state["is_file"] = {}, None, False
        state["text"] = bytearray()

    def on_header_field(data, start, end):
        state["field"] += data[start:end]

    def on_header_value(data, start, end):
        state["value"] += data[start:end]
        if len(state["value"]) > 4096:
            raise UploadError(400, "multipart part header longer than 4096 bytes")

    def on_header_end():
        state["headers"][state["field"].decode("latin-1").lower()] = state["value"]
        state["field"], state["value"] = b"", b""

    def on_headers_finished():
        _, opts = parse_options_header(state["headers"].get("content-disposition", b""))
        name = opts.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        if name == "file":
            if state["seen_file"]:
                raise UploadError(400, "multipart body has more than one 'file' field")
            state["seen_file"] = state["is_file"] = True
            fn = opts.get(b"filename")
            sink.filename = fn.decode("utf-8", "replace") if fn is not None else None

    def on_part_data(data, start, end):
        if state["is_file"]:
            sink.write(bytes(data[start:end]))
        else:
            state["text"] += data[start:end]
            if len(state["text"]) > MAX_TEXT_FIELD:
                raise UploadError(400, f"multipart field {state['name']!r} longer than {MAX_TEXT_FIELD} bytes")

    def on_part_end():
        if not state["is_file"] and state["name"]:
            fields[state["name"]] = state["text"].decode("utf-8", "replace")

    try:
        parser = MultipartParser(boundary, {
            "on_part_begin": on_part_begin, "on_header_field": on_header_field,
            "on_header_value": on_header_value, "on_header_end": on_header_end,
            "on_headers_finished": on_headers_finished, "on_part_data": on_part_data,
            "on_part_end": on_part_end,
        })
    except Exception as exc:
        raise UploadError(400, f"malformed multipart boundary: {exc}") from None
    try:
        async for chunk in body:
            parser.write(chunk)
        parser.finalize()
    except UploadError:
        raise
    except Exception as exc:  # the parser's own complaints about a malformed body
        raise UploadError(400, f"malformed multipart body: {exc}") from None
    if not state["seen_file"]:
        raise UploadError(400, "multipart body has no 'file' field")
    return fields


async def receive(body: AsyncIterator[bytes], *, content_type: str | None, content_length: str | None,
                  filename: str | None, dest_dir: Path, stem: str, max_bytes: int) -> Upload:
    """Stream an upload into ``dest_dir/stem<ext>``; UploadError on anything refused.

    Nothing is left behind on refusal: the ``.part`` file is removed.
    """
    if content_length is not None:
        try:
            declared = int(content_length)
        except ValueError:
            raise UploadError(400, f"Content-Length {content_length!r} is not an integer") from None
        if declared > max_bytes:
            raise UploadError(413, f"upload of {declared} bytes is larger than the limit of {max_bytes} bytes")
    ctype, opts = parse_options_header(content_type or "application/octet-stream")
    ctype = ctype.decode("latin-1").lower()
    dest_dir.mkdir(parents=True, exist_ok=True)
    part = dest_dir / f"{stem}.part"
    try:
        sink = _Sink(part, max_bytes)
    except OSError as exc:
        raise UploadError(507, f"cannot store the upload: {exc.strerror or exc}") from None
    sink.filename = filename
    try:
        if ctype == "multipart/form-data":
            boundary = opts.get(b"boundary")
            if not boundary:
                raise UploadError(400, "multipart/form-data without a boundary")
            if len(boundary) > MAX_BOUNDARY:  # RFC 2046: 1 to 70 characters
                raise UploadError(400, f"multipart boundary of {len(boundary)} characters: at most {MAX_BOUNDARY}")
            fields = await _multipart(body, sink, boundary)
        else:  # any other type is taken as the raw file: sniffing, not the label, decides
            fields = await _raw(body, sink)
        sink.finish_sniff()
        sink.close()
        path = dest_dir / (stem + extension_for(sink.kind, bytes(sink.head)))
        os.replace(part, path)
        return Upload(path=path, kind=sink.kind, size=sink.size, filename=sink.filename, fields=fields)
    except OSError as exc:  # the disk, not the client: full, read-only, quota
        sink.close()
        part.unlink(missing_ok=True)
        raise UploadError(507, f"cannot store the upload: {exc.strerror or exc}") from None
    except BaseException:
        sink.close()
        part.unlink(missing_ok=True)
        raise
