"""PMTiles v3 archives: a streaming writer and a reader, written from the specification
(https://github.com/protomaps/PMTiles/blob/main/spec/v3/spec.md); the protomaps ``pmtiles``
Python package is the independent peer in the tests.

Layout written (the spec's recommended order)::

    header            127 bytes, little-endian: magic "PMTiles", version 3, section offsets and
                      lengths, tile counts, clustered flag, compressions, tile type, min/max zoom,
                      bounds and centre (degrees x 1e7, WGS84) and centre zoom
    root directory    gzip; header + root fit in the first 16,384 bytes (one range request)
    metadata          gzip JSON
    leaf directories  gzip, present when the root alone would not fit
    tile data         the tiles in Hilbert tile-ID order (clustered); identical tiles stored once

Tile IDs: zoom z's tiles follow all lower zooms' (``(4^z - 1) / 3`` of them), each zoom along a
Hilbert curve. A directory is varints: the entry count, then the tile-ID deltas, run lengths,
lengths and offsets (0 = right after the previous entry, else offset + 1), each as one column. An
entry with run length 0 points to a leaf directory (offset relative to the leaf section); run
length n > 0 says the n consecutive tile IDs from its ID share the entry's bytes.

Why our own writer rather than ``pmtiles.writer``: that one streams the tile bytes to a temporary
file, but it de-duplicates by Python's 64-bit ``hash()`` of the bytes (a collision would silently
give one tile another's contents), keeps a Python object per tile and joins leaf directories by
repeated ``bytes +=``. Ours keeps three 8-byte integers per tile in arrays, de-duplicates tiles
of up to ``DEDUP_MAX_BYTES`` by a 128-bit BLAKE2b digest (blank, void and flat tiles are small;
large terrain tiles are practically never identical), and accepts tiles in any order: they go to a
temporary file beside the output as they come, and ``finish`` copies them out in tile-ID order
after the directories. Memory: 24 bytes per tile plus ~150 bytes per distinct small tile, never
the tiles themselves.

Errors are ``PMTilesError`` (an ``IngestError``): one line naming the file and what is wrong.
"""
from __future__ import annotations

import gzip
import hashlib
import json
import os
import threading
import uuid
import zlib
from array import array
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from .tileset import TileSetError

MAGIC = b"PMTiles"
VERSION = 3
HEADER_BYTES = 127
ROOT_MAX_BYTES = 16384 - HEADER_BYTES
"""The compressed root directory's budget: header + root within the first 16 KiB."""
LEAF_START_ENTRIES = 4096
"""Entries per leaf directory to try first (doubled until the root fits), as go-pmtiles does."""
DEDUP_MAX_BYTES = 16384
"""Tiles up to this size are de-duplicated by digest (see the module doc)."""
MAX_ZOOM = 31  # tile IDs of zoom 32 overflow 64 bits

# header enums (spec: Compression, TileType)
COMPRESSION_UNKNOWN, COMPRESSION_NONE, COMPRESSION_GZIP, COMPRESSION_BROTLI, COMPRESSION_ZSTD = range(5)
TILE_UNKNOWN, TILE_MVT, TILE_PNG, TILE_JPEG, TILE_WEBP, TILE_AVIF = range(6)
TILE_TYPE_NAMES = {TILE_UNKNOWN: "unknown", TILE_MVT: "mvt", TILE_PNG: "png", TILE_JPEG: "jpeg",
                   TILE_WEBP: "webp", TILE_AVIF: "avif", 6: "mlt"}
TILE_MIME = {TILE_MVT: "application/vnd.mapbox-vector-tile", TILE_PNG: "image/png",
             TILE_JPEG: "image/jpeg", TILE_WEBP: "image/webp", TILE_AVIF: "image/avif"}


class PMTilesError(TileSetError):
    """A PMTiles archive that cannot be written or read (the message names the path)."""


# ---------------------------------------------------------------------------------------------
# Tile IDs (Hilbert curve per zoom)

_BASE = [((1 << (2 * z)) - 1) // 3 for z in range(MAX_ZOOM + 2)]  # first tile ID of zoom z


def zxy_to_tileid(z: int, x: int, y: int) -> int:
    """Tile ID of tile (z, x, y) (XYZ scheme: y = 0 at the north)."""
    if not (0 <= z <= MAX_ZOOM):
        raise ValueError(f"zoom {z} outside 0..{MAX_ZOOM}")
    n = 1 << z
    if not (0 <= x < n and 0 <= y < n):
        raise ValueError(f"tile {z}/{x}/{y} outside zoom {z}'s 0..{n - 1}")
    d = 0
    s = n >> 1
    while s > 0:
        rx = 1 if x & s else 0
        ry = 1 if y & s else 0
        d += s * s * ((3 * rx) ^ ry)
        if ry == 0:  # rotate the quadrant
            if rx == 1:
                x = s - 1 - (x & (s - 1))
                y = s - 1 - (y & (s - 1))
            x, y = y, x
        s >>= 1
    return _BASE[z] + d


def tileid_to_zxy(tile_id: int) -> tuple[int, int, int]:
    """(z, x, y) of a tile ID (the inverse of ``zxy_to_tileid``)."""
    if tile_id < 0 or tile_id >= _BASE[MAX_ZOOM + 1]:
        raise ValueError(f"tile ID {tile_id} outside 0..{_BASE[MAX_ZOOM + 1] - 1}")
    z = 0
    while _BASE[z + 1] <= tile_id:
        z += 1
    t = tile_id - _BASE[z]
    x = y = 0
    s = 1
    n = 1 << z
    while s < n:
        rx = 1 & (t // 2)
        ry = 1 & (t ^ rx)
        if ry == 0:
            if rx == 1:
                x = s - 1 - x
                y = s - 1 - y
            x, y = y, x
        x += s * rx
        y += s * ry
        t //= 4
        s <<= 1
    return z, x, y


def tileids(z: int, xs, ys) -> np.ndarray:
    """Vectorised ``zxy_to_tileid`` for one zoom: uint64 IDs of tiles (z, xs[i], ys[i])."""
    x = np.asarray(xs, dtype=np.int64).copy()
    y = np.asarray(ys, dtype=np.int64).copy()
    n = 1 << z
    if x.size and (x.min() < 0 or y.min() < 0 or x.max() >= n or y.max() >= n):
        raise ValueError(f"tile x/y outside zoom {z}'s 0..{n - 1}")
    d = np.zeros(x.shape, np.int64)
    s = n >> 1
    while s > 0:
        rx = ((x & s) != 0).astype(np.int64)
        ry = ((y & s) != 0).astype(np.int64)
        d += s * s * ((3 * rx) ^ ry)
        flip = (ry == 0) & (rx == 1)
        xm, ym = x & (s - 1), y & (s - 1)
        xm = np.where(flip, s - 1 - xm, xm)
        ym = np.where(flip, s - 1 - ym, ym)
        swap = ry == 0
        x, y = np.where(swap, ym, xm), np.where(swap, xm, ym)
        s >>= 1
    return (d + _BASE[z]).astype(np.uint64)


# ---------------------------------------------------------------------------------------------
# Varints and directories

def encode_varints(values) -> bytes:
    """Unsigned LEB128 varints of non-negative integers, concatenated (vectorised, in chunks of
    64 Ki values so a million-entry directory needs a few MB of scratch, not hundreds)."""
    v = np.asarray(values, dtype=np.uint64).ravel()
    if v.size > _VARINT_CHUNK:
        return b"".join(encode_varints(v[i:i + _VARINT_CHUNK]) for i in range(0, v.size, _VARINT_CHUNK))
    if v.size == 0:
        return b""
    k = np.arange(10, dtype=np.uint64) * np.uint64(7)
    shifted = v[:, None] >> k[None, :]  # the value from each 7-bit group up
    nbytes = np.maximum(1, np.count_nonzero(shifted, axis=1))
    out = (shifted & np.uint64(0x7F)).astype(np.uint8)
    out[:, :-1] |= np.where(shifted[:, 1:] != 0, np.uint8(0x80), np.uint8(0))  # more groups follow
    return out[np.arange(10)[None, :] < nbytes[:, None]].tobytes()


_VARINT_CHUNK = 1 << 16


def decode_varints(data: bytes, count: int | None = None) -> np.ndarray:
    """The varints in ``data`` as uint64 (all of them, or the first ``count``). Raises ValueError
    on a varint cut off at the end or longer than 64 bits."""
    b = np.frombuffer(data, dtype=np.uint8)
    ends = np.flatnonzero(b < 0x80)
    if count is not None:
        if ends.size < count:
            raise ValueError(f"{ends.size} varints where {count} were expected")
        ends = ends[:count]
        b = b[: (ends[-1] + 1) if count else 0]
    elif b.size and (ends.size == 0 or ends[-1] != b.size - 1):
        raise ValueError("a varint runs past the end")
    if ends.size == 0:
        return np.zeros(0, np.uint64)
    starts = np.concatenate([[0], ends[:-1] + 1])
    lengths = ends - starts + 1
    if lengths.max() > 10:
        raise ValueError("a varint longer than 10 bytes")
    pos = np.arange(b.size) - np.repeat(starts, lengths)  # byte index within its varint
    vals = (b.astype(np.uint64) & np.uint64(0x7F)) << (pos.astype(np.uint64) * np.uint64(7))
    return np.add.reduceat(vals, starts).astype(np.uint64)


@dataclass
class Directory:
    """One directory's entries as parallel uint64 arrays (tile-ID order).

    tile_id: first tile ID of the entry; run_length: 0 = a leaf directory, n = n tiles sharing the
    bytes; offset: bytes from the start of the tile data (tiles) or of the leaf section (leaves);
    length: bytes.
    """

    tile_id: np.ndarray
    run_length: np.ndarray
    length: np.ndarray
    offset: np.ndarray

    def __len__(self) -> int:
        return int(self.tile_id.size)

    def find(self, tile_id: int) -> int | None:
        """Index of the entry holding ``tile_id`` (a tile run containing it, or the leaf whose range
        may hold it), or None."""
        i = int(np.searchsorted(self.tile_id, np.uint64(tile_id), side="right")) - 1
        if i < 0:
            return None
        rl = int(self.run_length[i])
        if rl == 0 or tile_id - int(self.tile_id[i]) < rl:
            return i
        return None


def serialize_directory(d: Directory) -> bytes:
    """A directory's varint bytes, gzip-compressed (the spec's layout)."""
    n = len(d)
    ids = d.tile_id.astype(np.uint64)
    deltas = np.diff(ids, prepend=np.uint64(0)) if n else ids
    offs = d.offset.astype(np.uint64) + np.uint64(1)
    if n > 1:
        follows = d.offset[1:] == d.offset[:-1] + d.length[:-1]
        offs[1:][follows] = 0
    raw = encode_varints(np.concatenate([[np.uint64(n)], deltas, d.run_length, d.length, offs]))
    return gzip.compress(raw, compresslevel=6, mtime=0)


def deserialize_directory(data: bytes, compression: int = COMPRESSION_GZIP) -> Directory:
    """Parse a (compressed) directory. Raises ValueError on malformed bytes."""
    if compression == COMPRESSION_GZIP:
        try:
            data = gzip.decompress(data)
        except (OSError, EOFError, zlib.error) as exc:
            raise ValueError(f"bad gzip: {exc}") from None
    elif compression != COMPRESSION_NONE:
        raise ValueError(f"internal compression {compression} not supported (gzip or none)")
    head = decode_varints(data[:10], 1) if data else None
    if head is None or head.size == 0:
        raise ValueError("empty directory")
    n = int(head[0])
    if 4 * n > len(data):  # each entry needs at least 4 bytes
        raise ValueError(f"directory claims {n} entries in {len(data)} bytes")
    v = decode_varints(data, 1 + 4 * n)
    v = v[1:]
    ids = np.cumsum(v[:n], dtype=np.uint64)
    run, length, raw_off = v[n:2 * n], v[2 * n:3 * n], v[3 * n:4 * n]
    offset = np.empty(n, np.uint64)
    # offset 0 = right after the previous entry: a running sum over each stretch of zeros
    if n:
        if raw_off[0] == 0:
            raise ValueError("first directory entry has no offset")
        explicit = raw_off != 0
        starts = np.flatnonzero(explicit)
        group = np.cumsum(explicit) - 1  # which explicit entry each entry follows
        base = raw_off[starts] - np.uint64(1)
        csum = np.concatenate([[np.uint64(0)], np.cumsum(length, dtype=np.uint64)])
        # offset[i] = base[g] + sum(length[starts[g] : i])
        offset[:] = base[group] + (csum[:-1] - csum[starts[group]])
    return Directory(ids, run.copy(), length.copy(), offset)


# ---------------------------------------------------------------------------------------------
# Header

@dataclass
class Header:
    """The 127-byte header's fields. Bounds and centre in WGS84 degrees."""

    root_offset: int = 0
    root_length: int = 0
    metadata_offset: int = 0
    metadata_length: int = 0
    leaf_offset: int = 0
    leaf_length: int = 0
    tile_data_offset: int = 0
    tile_data_length: int = 0
    addressed_tiles: int = 0
    tile_entries: int = 0
    tile_contents: int = 0
    clustered: bool = True
    internal_compression: int = COMPRESSION_GZIP
    tile_compression: int = COMPRESSION_NONE
    tile_type: int = TILE_PNG
    min_zoom: int = 0
    max_zoom: int = 0
    bounds: tuple[float, float, float, float] = (-180.0, -85.0511287, 180.0, 85.0511287)
    center: tuple[float, float, int] = (0.0, 0.0, 0)  # lon, lat, zoom

    def pack(self) -> bytes:
        def e7(v: float) -> int:
            return int(round(v * 1e7))

        w, s, e, n = self.bounds
        clon, clat, cz = self.center
        b = bytearray(MAGIC + bytes([VERSION]))
        for v in (self.root_offset, self.root_length, self.metadata_offset, self.metadata_length,
                  self.leaf_offset, self.leaf_length, self.tile_data_offset, self.tile_data_length,
                  self.addressed_tiles, self.tile_entries, self.tile_contents):
            b += int(v).to_bytes(8, "little")
        b += bytes([1 if self.clustered else 0, self.internal_compression, self.tile_compression,
                    self.tile_type, self.min_zoom, self.max_zoom])
        for v in (w, s, e, n):
            b += e7(v).to_bytes(4, "little", signed=True)
        b += bytes([int(cz)])
        for v in (clon, clat):
            b += e7(v).to_bytes(4, "little", signed=True)
        assert len(b) == HEADER_BYTES
        return bytes(b)

    @classmethod
    def unpack(cls, b: bytes, where: str = "archive") -> "Header":
        """Parse a header; ``where`` names the file in errors."""
        if len(b) < HEADER_BYTES:
            raise PMTilesError(f"{where}: truncated: {len(b)} bytes, a PMTiles header is {HEADER_BYTES}")
        if b[:7] != MAGIC:
            raise PMTilesError(f"{where}: not a PMTiles archive (starts {b[:7]!r}, expected {MAGIC!r})")
        if b[7] != VERSION:
            raise PMTilesError(f"{where}: PMTiles version {b[7]} not supported (only version {VERSION})")

        def u64(i: int) -> int:
            return int.from_bytes(b[8 + 8 * i: 16 + 8 * i], "little")

        def i32(o: int) -> float:
            return int.from_bytes(b[o:o + 4], "little", signed=True) / 1e7

        return cls(*(u64(i) for i in range(11)), clustered=b[96] == 1, internal_compression=b[97],
                   tile_compression=b[98], tile_type=b[99], min_zoom=b[100], max_zoom=b[101],
                   bounds=(i32(102), i32(106), i32(110), i32(114)), center=(i32(119), i32(123), b[118]))


# ---------------------------------------------------------------------------------------------
# Writing

def _atomic_target(path: Path) -> Path:
    return path.parent / f".{path.name}.staging-{os.getpid()}-{uuid.uuid4().hex[:8]}"


class Writer:
    """Stream tiles into a PMTiles v3 archive at ``path``.

    ``add(z, x, y, data)`` in any order (each tile once); ``finish(metadata, ...)`` writes the
    archive beside ``path`` and renames it into place, so a reader never sees a half archive;
    ``abort()`` (or an exception inside ``with``) leaves ``path`` as it was. The tile bytes wait in
    a temporary file in ``path``'s folder (same file system as the output, sized like it).
    """

    def __init__(self, path: Path | str, *, tile_type: int = TILE_PNG,
                 tile_compression: int = COMPRESSION_NONE, root_max_bytes: int = ROOT_MAX_BYTES,
                 leaf_start_entries: int = LEAF_START_ENTRIES):
        self.path = Path(path)
        self.tile_type, self.tile_compression = tile_type, tile_compression
        self.root_max_bytes, self.leaf_start_entries = root_max_bytes, leaf_start_entries
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stage = _atomic_target(self.path)
        self._tmp = open(self._stage.with_name(self._stage.name + ".tiles"), "w+b")
        self._ids = array("Q")
        self._off = array("Q")
        self._len = array("Q")
        self._digests: dict[bytes, int] = {}  # small tiles: digest -> temp offset
        self._size = 0
        self._staged = False  # finished, waiting for publish()
        self._done = False  # published or aborted

    def __enter__(self) -> "Writer":
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if not self._done:  # an exception, or never finished / published: leave path as it was
            self.abort()

    def add(self, z: int, x: int, y: int, data: bytes) -> None:
        """Add tile (z, x, y) (XYZ) with its encoded bytes."""
        self.add_id(zxy_to_tileid(z, x, y), data)

    def add_id(self, tile_id: int, data: bytes) -> None:
        """Add a tile by tile ID."""
        if self._done or self._staged:
            raise PMTilesError(f"{self.path}: writer already finished")
        n = len(data)
        if n == 0:
            raise PMTilesError(f"{self.path}: empty tile {tileid_to_zxy(tile_id)} (leave it out instead)")
        off = None
        key = None
        if n <= DEDUP_MAX_BYTES:
            key = hashlib.blake2b(data, digest_size=16).digest()
            off = self._digests.get(key)
        if off is None:
            off = self._size
            self._tmp.write(data)
            self._size += n
            if key is not None:
                self._digests[key] = off
        self._ids.append(tile_id)
        self._off.append(off)
        self._len.append(n)

    def __len__(self) -> int:
        return len(self._ids)

    def abort(self) -> None:
        """Drop everything written; ``path`` is untouched."""
        if not self._tmp.closed:
            self._tmp.close()
        for p in (self._stage, self._stage.with_name(self._stage.name + ".tiles")):
            try:
                os.unlink(p)
            except FileNotFoundError:
                pass
        self._done = True

    def finish(self, metadata: dict, *, bounds: tuple[float, float, float, float] | None = None,
               center: tuple[float, float, int] | None = None, min_zoom: int | None = None,
               max_zoom: int | None = None, publish: bool = True) -> Header:
        """Write the archive: header, root directory, metadata (JSON), leaves, tiles in tile-ID
        order. bounds (w, s, e, n) / center (lon, lat, zoom) WGS84 degrees (default: the whole
        world / its middle at min zoom); min/max zoom default to the tiles'. publish: rename it to
        ``path`` now (else call ``publish()`` later: several archives written, then published
        together). Returns the header."""
        if self._done or self._staged:
            raise PMTilesError(f"{self.path}: writer already finished")
        try:
            h = self._finish(metadata, bounds, center, min_zoom, max_zoom)
        except BaseException:
            self.abort()
            raise
        self._staged = True
        if publish:
            self.publish()
        return h

    def publish(self) -> Path:
        """Rename the finished archive into place (replacing any file there); returns ``path``."""
        if not self._staged or self._done:
            raise PMTilesError(f"{self.path}: nothing finished to publish")
        os.replace(self._stage, self.path)
        self._done = True
        return self.path

    def _finish(self, metadata, bounds, center, min_zoom, max_zoom) -> Header:
        if not self._ids:
            raise PMTilesError(f"{self.path}: no tiles to write")
        ids = np.frombuffer(self._ids, dtype=np.uint64)
        toff = np.frombuffer(self._off, dtype=np.uint64)
        tlen = np.frombuffer(self._len, dtype=np.uint64)
        order = np.argsort(ids, kind="stable")
        ids, toff, tlen = ids[order], toff[order], tlen[order]
        dup = np.flatnonzero(ids[1:] == ids[:-1])
        if dup.size:
            z, x, y = tileid_to_zxy(int(ids[dup[0]]))
            raise PMTilesError(f"{self.path}: tile {z}/{x}/{y} added twice")

        # Final layout of the contents: each distinct temp offset once, in order of first use.
        uniq, first = np.unique(toff, return_index=True)
        by_first = np.argsort(first, kind="stable")
        content_toff = uniq[by_first]  # temp offsets in output order
        content_len = tlen[first[by_first]]
        content_off = np.concatenate([[0], np.cumsum(content_len, dtype=np.uint64)[:-1]]).astype(np.uint64)
        final_of_uniq = np.empty_like(content_off)
        final_of_uniq[by_first] = content_off
        foff = final_of_uniq[np.searchsorted(uniq, toff)]

        # Run lengths: consecutive IDs with the same bytes share one entry.
        new_run = np.ones(ids.size, bool)
        new_run[1:] = (ids[1:] != ids[:-1] + np.uint64(1)) | (foff[1:] != foff[:-1])
        starts = np.flatnonzero(new_run)
        runs = np.diff(np.concatenate([starts, [ids.size]])).astype(np.uint64)
        entries = Directory(ids[starts], runs, tlen[starts], foff[starts])

        root, leaves = self._directories(entries)
        meta = gzip.compress(json.dumps(metadata, separators=(",", ":")).encode("utf-8"), mtime=0)
        zooms = [tileid_to_zxy(int(ids[0]))[0], tileid_to_zxy(int(ids[-1]))[0]]
        h = Header()
        h.root_offset, h.root_length = HEADER_BYTES, len(root)
        h.metadata_offset, h.metadata_length = h.root_offset + h.root_length, len(meta)
        h.leaf_offset, h.leaf_length = h.metadata_offset + h.metadata_length, len(leaves)
        h.tile_data_offset = h.leaf_offset + h.leaf_length
        h.tile_data_length = int(content_len.sum())
        h.addressed_tiles, h.tile_entries, h.tile_contents = int(ids.size), len(entries), int(content_toff.size)
        h.clustered = True
        h.tile_type, h.tile_compression = self.tile_type, self.tile_compression
        h.min_zoom = zooms[0] if min_zoom is None else int(min_zoom)
        h.max_zoom = zooms[1] if max_zoom is None else int(max_zoom)
        if bounds is not None:
            h.bounds = tuple(float(v) for v in bounds)  # type: ignore[assignment]
        if center is not None:
            h.center = (float(center[0]), float(center[1]), int(center[2]))
        else:
            w, s, e, n = h.bounds
            h.center = ((w + e) / 2.0, (s + n) / 2.0, h.min_zoom)

        with open(self._stage, "wb") as out:
            out.write(h.pack())
            out.write(root)
            out.write(meta)
            out.write(leaves)
            self._copy_contents(out, content_toff, content_len)
            out.flush()
            os.fsync(out.fileno())
        self._tmp.close()
        os.unlink(self._tmp.name)
        return h

    def _copy_contents(self, out, toff: np.ndarray, tlen: np.ndarray) -> None:
        """Copy the contents from the temp file in output order (sequential runs read in one go)."""
        fd = self._tmp.fileno()
        self._tmp.flush()
        i, n = 0, toff.size
        chunk = 8 << 20
        while i < n:
            j, start = i, int(toff[i])
            end = start + int(tlen[i])
            while j + 1 < n and int(toff[j + 1]) == end and end - start < chunk:  # contiguous
                j += 1
                end += int(tlen[j])
            out.write(os.pread(fd, end - start, start))
            i = j + 1

    def _directories(self, entries: Directory) -> tuple[bytes, bytes]:
        root = serialize_directory(entries)
        if len(root) <= self.root_max_bytes:
            return root, b""
        leaf_size = self.leaf_start_entries
        while True:
            leaves = []
            heads, offs, lens = [], [], []
            at = 0
            for i in range(0, len(entries), leaf_size):
                sl = slice(i, i + leaf_size)
                leaf = serialize_directory(Directory(entries.tile_id[sl], entries.run_length[sl],
                                                     entries.length[sl], entries.offset[sl]))
                heads.append(entries.tile_id[i])
                offs.append(at)
                lens.append(len(leaf))
                leaves.append(leaf)
                at += len(leaf)
            root = serialize_directory(Directory(np.array(heads, np.uint64), np.zeros(len(heads), np.uint64),
                                                 np.array(lens, np.uint64), np.array(offs, np.uint64)))
            if len(root) <= self.root_max_bytes:
                return root, b"".join(leaves)
            if len(heads) == 1:
                raise PMTilesError(f"{self.path}: a root directory of one leaf takes {len(root)} bytes, "
                                   f"over the budget of {self.root_max_bytes}")
            leaf_size *= 2


# ---------------------------------------------------------------------------------------------
# Reading

class Reader:
    """A PMTiles v3 archive opened for reading (thread-safe: positional reads, locked caches).

    header: the parsed ``Header``; metadata: the JSON metadata; ``get(z, x, y)`` -> the tile's
    bytes or None; ``tiles()`` every tile in tile-ID order. The root directory is parsed once;
    leaf directories are cached (the ``leaf_cache`` most recent). Every structural problem
    (truncated file, wrong magic or version, a section beyond the end, a corrupt directory) raises
    ``PMTilesError`` naming the file.
    """

    def __init__(self, path: Path | str, *, leaf_cache: int = 64):
        self.path = Path(path)
        try:
            self._fd = os.open(self.path, os.O_RDONLY)
        except FileNotFoundError:
            raise PMTilesError(f"archive not found: {self.path}") from None
        except OSError as exc:
            raise PMTilesError(f"cannot open {self.path}: {exc.strerror}") from None
        try:
            self.size = os.fstat(self._fd).st_size
            self.header = Header.unpack(os.pread(self._fd, HEADER_BYTES, 0), str(self.path))
            h = self.header
            for name, off, length in (("root directory", h.root_offset, h.root_length),
                                      ("metadata", h.metadata_offset, h.metadata_length),
                                      ("leaf directories", h.leaf_offset, h.leaf_length),
                                      ("tile data", h.tile_data_offset, h.tile_data_length)):
                if off + length > self.size:
                    raise PMTilesError(f"{self.path}: truncated: the {name} ends at byte {off + length} "
                                       f"but the file has {self.size}")
            if h.root_length == 0:
                raise PMTilesError(f"{self.path}: no root directory")
            self.root = self._directory(h.root_offset, h.root_length, "root directory")
            self._leaves: OrderedDict[tuple[int, int], Directory] = OrderedDict()
            self._leaf_cache = leaf_cache
            self._lock = threading.Lock()
            self._metadata = None
        except BaseException:
            os.close(self._fd)
            self._fd = -1  # else __del__ would close the number again, by then maybe another file's
            raise

    # -- plumbing
    def _read(self, offset: int, length: int) -> bytes:
        b = os.pread(self._fd, length, offset)
        if len(b) != length:
            raise PMTilesError(f"{self.path}: truncated: {length} bytes wanted at {offset}, {len(b)} there")
        return b

    def _directory(self, offset: int, length: int, what: str) -> Directory:
        try:
            d = deserialize_directory(self._read(offset, length), self.header.internal_compression)
        except ValueError as exc:
            raise PMTilesError(f"{self.path}: corrupt {what} at byte {offset}: {exc}") from None
        if len(d) > 1 and np.any(d.tile_id[1:] <= d.tile_id[:-1]):
            raise PMTilesError(f"{self.path}: corrupt {what} at byte {offset}: tile IDs not increasing")
        ends = d.tile_id + d.run_length  # a run may not reach into the next entry or past zoom 31
        if len(d) and (np.any(ends < d.tile_id) or np.any(ends[:-1] > d.tile_id[1:])
                       or int(ends[-1]) > _BASE[MAX_ZOOM + 1]):
            raise PMTilesError(f"{self.path}: corrupt {what} at byte {offset}: overlapping tile runs")
        return d

    def _leaf(self, offset: int, length: int) -> Directory:
        key = (offset, length)
        with self._lock:
            d = self._leaves.get(key)
            if d is not None:
                self._leaves.move_to_end(key)
                return d
        if offset + length > self.header.leaf_length:
            raise PMTilesError(f"{self.path}: corrupt directory: a leaf at {offset}+{length} lies beyond "
                               f"the leaf section ({self.header.leaf_length} bytes)")
        d = self._directory(self.header.leaf_offset + offset, length, "leaf directory")
        with self._lock:
            self._leaves[key] = d
            while len(self._leaves) > self._leaf_cache:
                self._leaves.popitem(last=False)
        return d

    def close(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1

    def __enter__(self) -> "Reader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - best effort
        try:
            self.close()
        except Exception:
            pass

    # -- API
    @property
    def metadata(self) -> dict:
        """The archive's JSON metadata (decompressed, parsed; cached)."""
        if self._metadata is None:
            h = self.header
            raw = self._read(h.metadata_offset, h.metadata_length)
            try:
                if h.internal_compression == COMPRESSION_GZIP:
                    raw = gzip.decompress(raw)
                elif h.internal_compression != COMPRESSION_NONE:
                    raise PMTilesError(f"{self.path}: internal compression {h.internal_compression} "
                                       f"not supported (gzip or none)")
                md = json.loads(raw.decode("utf-8")) if raw else {}
            except (OSError, EOFError, zlib.error, UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise PMTilesError(f"{self.path}: corrupt metadata: {exc}") from None
            if not isinstance(md, dict):
                raise PMTilesError(f"{self.path}: metadata is not a JSON object")
            self._metadata = md
        return self._metadata

    def locate(self, z: int, x: int, y: int) -> tuple[int, int] | None:
        """(absolute offset, length) of tile (z, x, y)'s bytes in the file, or None."""
        try:
            tid = zxy_to_tileid(z, x, y)
        except ValueError:
            return None
        d = self.root
        for _depth in range(4):
            i = d.find(tid)
            if i is None:
                return None
            if int(d.run_length[i]) > 0:
                return self.header.tile_data_offset + int(d.offset[i]), int(d.length[i])
            d = self._leaf(int(d.offset[i]), int(d.length[i]))
        raise PMTilesError(f"{self.path}: corrupt directory: leaves nested deeper than 3")

    def get(self, z: int, x: int, y: int) -> bytes | None:
        """Tile (z, x, y)'s bytes, or None where the archive has no such tile."""
        loc = self.locate(z, x, y)
        if loc is None:
            return None
        off, length = loc
        if off + length > self.size:
            raise PMTilesError(f"{self.path}: truncated: tile {z}/{x}/{y} ends at byte {off + length} "
                               f"but the file has {self.size}")
        return self._read(off, length)

    def entries(self) -> Iterator[tuple[int, int, int]]:
        """(tile_id, absolute offset, length) of every tile, in tile-ID order (runs expanded).
        Stops with PMTilesError where the directories address more tiles than the header says."""
        limit = self.header.addressed_tiles
        for n, e in enumerate(self._walk(self.root, 0), 1):
            if limit and n > limit:
                raise PMTilesError(f"{self.path}: corrupt directory: more tiles than the header's {limit}")
            yield e

    def _walk(self, d: Directory, depth: int):
        if depth > 3:
            raise PMTilesError(f"{self.path}: corrupt directory: leaves nested deeper than 3")
        base = self.header.tile_data_offset
        for tid, rl, length, off in zip(d.tile_id.tolist(), d.run_length.tolist(), d.length.tolist(),
                                        d.offset.tolist()):
            if rl == 0:
                yield from self._walk(self._leaf(off, length), depth + 1)
            else:
                for k in range(rl):
                    yield tid + k, base + off, length

    def tiles(self) -> Iterator[tuple[tuple[int, int, int], bytes]]:
        """((z, x, y), bytes) of every tile in tile-ID order."""
        for tid, off, length in self.entries():
            if off + length > self.size:
                z, x, y = tileid_to_zxy(tid)
                raise PMTilesError(f"{self.path}: truncated: tile {z}/{x}/{y} ends at byte {off + length} "
                                   f"but the file has {self.size}")
            yield tileid_to_zxy(tid), self._read(off, length)


def is_pmtiles(path: Path | str) -> bool:
    """True if ``path`` is a file starting with the PMTiles magic."""
    try:
        with open(path, "rb") as fh:
            return fh.read(7) == MAGIC
    except OSError:
        return False
