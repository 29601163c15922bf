"""Reader for the USGS "Optional ASCII DEM" format (the ``.dem`` files of the 1990s).

``read(path)`` returns a ``UsgsDem``: ``elevation`` (float32, rows x cols, row 0 north, NaN for
void, **metres** — feet are converted), ``geotransform`` (GDAL's six numbers, placed as GDAL's
USGSDEM driver places them), ``crs`` (an EPSG code where one exists), the A-record fields in
``header`` (also readable as attributes: ``dem.zone``, ``dem.horizontal_datum``...), the type C
accuracy record in ``accuracy``, and ``to_grid()`` for the rest of ingest.

The format, briefly (USGS "Standards for Digital Elevation Models", Part 2, 1998):

- A record (bytes 0..1023): fixed-width Fortran fields (I6 integers, D24.15 reals with ``D``
  exponents, E12.6 resolutions). Byte offsets below are 0-based. "Old format" files end the A
  record at byte 864 (no datum fields: NAD27 is assumed, as GDAL does).
- B records, one per profile (a south-to-north column of posts): a 144-byte header (row id,
  column id, m posts, 1, first-post x/y, local datum elevation, min, max) then m I6 elevations,
  146 in the first 1024-byte block and 170 in each following block. Elevation = raw x z
  resolution + local datum elevation; raw -32767 is void. UTM 7.5-minute quads have staggered
  profiles (different first-post y and m): the posts outside the quad are the void collar.
- C record (optional): accuracy statistics.

Layouts handled: 1024-byte blocks without delimiters (the standard, data from byte 1024, or 864,
893, 918, 1021 as seen in the wild), ``dd conv=unblock`` output (each block stripped of trailing
blanks and ended by LF), 1024+LF and 1024+CRLF blocks, one record per line; packed negative
fields (``-32767-32767``), junk after a profile's declared posts.

Where the A record's datum digits are misplaced (some SDTS2DEM and CDED writers put them one to
three bytes off the standard columns), the reader finds the (vertical, horizontal) datum pair
near its columns; ``header["horizontal_datum_offset"]`` says where it was read.

Differences from GDAL 3.6's driver, on purpose: elevations are float32 metres (GDAL keeps feet,
and for metre files with z resolution >= 1 it stores Int16, truncating ``raw x res + offset``
toward zero; we keep the exact value); the misplaced datum digits above (GDAL reads the standard
columns only); CRLF records (GDAL 3.6 cannot read them).

Bad input raises ``DemFormatError(offset, field, value)``, never anything else.
"""
from __future__ import annotations

import math
import mmap
import os
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from . import _usgsdem_fields as F
from .crs import SourceCRS, epsg_of
from .errors import IngestError
from .grid import Grid
from .lazygrid import LazyGrid
from .units import INTERNATIONAL_FOOT_M

max_posts: int = 400_000_000
"""A header declaring more posts (rows x profiles) than this is refused before allocation."""

VOID = -32767

PLANIMETRIC = {0: "geographic", 1: "utm", 2: "stateplane"}
GROUND_UNITS = {0: "radian", 1: "foot", 2: "metre", 3: "arcsecond"}
ELEVATION_UNITS = {1: "foot", 2: "metre"}
HORIZONTAL_DATUMS = {1: "NAD27", 2: "WGS72", 3: "WGS84", 4: "NAD83", 5: "OLD_HAWAIIAN", 6: "PUERTO_RICO"}
VERTICAL_DATUMS = {1: "local mean sea level", 2: "NGVD29", 3: "NAVD88"}
_GEOGRAPHIC_EPSG = {"NAD27": 4267, "NAD83": 4269, "WGS84": 4326, "WGS72": 4322,
                    "OLD_HAWAIIAN": 4135, "PUERTO_RICO": 4139}


class DemFormatError(IngestError):
    """A USGS DEM that cannot be read: ``offset`` (byte in the file), ``field``, ``value``."""

    def __init__(self, offset: int, field: str, value: Any, reason: str = "", path: str | None = None):
        self.offset = int(offset)
        self.field = field
        self.value = value
        self.reason = reason
        self.path = path
        where = f"{path}: " if path else ""
        why = f": {reason}" if reason else ""
        super().__init__(f"{where}USGS DEM byte {self.offset}, field {field}: {value!r}{why}")


@dataclass(frozen=True)
class DemHeader:
    """The A record. Ground coordinates are in the file's ground units (``ground_units``)."""

    name: str  # bytes 0..40, the file name / quad name
    free_text: str  # bytes 40..80
    se_corner: str  # bytes 109..135, SE corner as written (text)
    process_code: str
    origin_code: str
    dem_level: int | None
    pattern: int  # 1 regular, 2 random (4 seen in SDTS2DEM output)
    planimetric_system: int  # 0 geographic, 1 UTM, 2 State Plane
    zone: int | None  # UTM zone or State Plane zone code
    projection_params: tuple[float, ...]  # the 15 USGS projection parameters
    ground_units: int  # 0 radians, 1 feet, 2 metres, 3 arc-seconds
    elevation_units: int  # 1 feet, 2 metres
    sides: int | None
    corners: tuple[tuple[float, float], ...]  # SW, NW, NE, SE in ground units
    elevation_min: float | None  # file's elevation units
    elevation_max: float | None
    rotation: float | None  # radians, counter-clockwise
    accuracy_code: int | None
    resolution: tuple[float, float, float]  # x, y ground units per post; z elevation units per count
    profile_rows: int | None  # "rows" of profiles: 1 for a regular grid
    profile_count: int  # number of profiles (columns)
    old_format: bool  # A record ends at byte 864 (no datum fields)
    contour_interval: int | None
    contour_interval_units: int | None
    smallest_contour_interval: int | None
    smallest_contour_interval_units: int | None
    source_date: int | None
    revision_date: int | None
    inspection_flag: str
    validation_flag: int | None
    suspect_void_flag: int | None
    vertical_datum: int | None  # 1 local MSL, 2 NGVD29, 3 NAVD88
    horizontal_datum: int | None  # 1 NAD27, 2 WGS72, 3 WGS84, 4 NAD83, 5 Old Hawaii, 6 Puerto Rico
    horizontal_datum_offset: int | None  # byte where the datum digits were read (890 standard)
    data_edition: int | None
    percent_void: int | None
    vertical_datum_shift: float | None
    data_start: int  # byte offset of the first B record (blocked layouts) or its line
    layout: str  # "blocked", "lines" (unblocked / 1024+LF / CRLF)


@dataclass(frozen=True)
class UsgsDem:
    """One DEM read: see the module docstring for units and frames."""

    elevation: np.ndarray  # float32 rows x cols, row 0 north, NaN void, metres
    geotransform: tuple[float, float, float, float, float, float]  # GDAL's, source CRS units
    crs: int | None  # EPSG code, None where EPSG has none (State Plane feet, unknown datums)
    source_crs: SourceCRS
    header: DemHeader
    accuracy: dict[str, int] | None = None  # type C record when present
    path: str = ""
    profiles: dict[str, np.ndarray] = field(default_factory=dict, repr=False)

    def __getattr__(self, name: str) -> Any:
        # header fields as attributes (dem.zone, dem.horizontal_datum, ...)
        header = object.__getattribute__(self, "header")
        try:
            return getattr(header, name)
        except AttributeError:
            raise AttributeError(name) from None

    @property
    def shape(self) -> tuple[int, int]:
        return self.elevation.shape  # type: ignore[return-value]

    def to_grid(self) -> Grid:
        """The ``Grid`` for reprojection: same elevation, geotransform and a SourceCRS."""
        return Grid(self.elevation, self.geotransform, self.source_crs, pixel_is_point=True,
                    source=self.path, header=header_dict(self))


def header_dict(dem: UsgsDem) -> dict[str, Any]:
    """JSON-serialisable header fields (A record, datum names, CRS, C record) for ``heightcast info``."""
    h = asdict(dem.header)
    h["corners"] = [list(c) for c in dem.header.corners]
    h["projection_params"] = list(dem.header.projection_params)
    h["resolution"] = list(dem.header.resolution)
    h["planimetric_system_name"] = PLANIMETRIC.get(dem.header.planimetric_system, "unknown")
    h["ground_units_name"] = GROUND_UNITS.get(dem.header.ground_units, "unknown")
    h["elevation_units_name"] = ELEVATION_UNITS.get(dem.header.elevation_units, "metre")
    h["horizontal_datum_name"] = dem.source_crs.datum
    h["vertical_datum_name"] = VERTICAL_DATUMS.get(dem.header.vertical_datum or 0)
    h["epsg"] = dem.crs
    h["rows"], h["cols"] = (int(v) for v in dem.elevation.shape)
    h["geotransform"] = list(dem.geotransform)
    h["accuracy"] = dem.accuracy
    h["format"] = "usgsdem"
    return h


# ----------------------------------------------------------------------------------------------
# layout


@dataclass
class _Layout:
    a: bytes  # the A record padded to 1024 bytes
    blocks: np.ndarray  # uint8 (nblocks, 1024)
    offsets: np.ndarray  # int64 file offset of each block's byte 0
    data_start: int
    kind: str
    size: int  # file length


_B_HEAD = re.compile(rb"^ {5}1[ \d]{5}\d[ \d]{5}\d {5}1")


def _looks_like_b_header(data: bytes, p: int) -> bool:
    """Row id 1, a column id, m posts and 1, as right-justified I6 fields, then a real."""
    if not _B_HEAD.match(data[p : p + 24]):
        return False
    try:
        m = int(data[p + 12 : p + 18])
        x = F.float_field(data[p + 24 : p + 48])
    except ValueError:
        return False
    return m >= 0 and x is not None


def _layout(data: np.ndarray, size: int) -> _Layout:
    """Blocks of the file. data: uint8, the file's bytes then at least 1024 blanks."""
    if size < 864:
        raise DemFormatError(size, "A record", f"{size} bytes", "file too short for an A record (864 bytes)")
    head = data[: min(size, 1300)].tobytes()
    nl = head.find(b"\n", 0, 1026)
    if nl >= 0:
        return _line_layout(data[:size].tobytes(), nl)
    start = None
    if _looks_like_b_header(head, 1024):
        start = 1024
    else:
        for p in range(864, min(size, 1200)):
            if _looks_like_b_header(head, p):
                start = p
                break
    if start is None:
        raise DemFormatError(1024, "first B record", head[1024:1048],
                             "no B record header (row 1, column, posts, 1) between bytes 864 and 1200")
    n = (size - start + F.BLOCK - 1) // F.BLOCK
    if len(data) >= start + n * F.BLOCK:
        # whole blocks (or a blank-padded buffer): a view, no copy
        blocks = data[start : start + n * F.BLOCK].reshape(n, F.BLOCK)
    else:  # a memory-mapped file ending inside a block: pad a copy with blanks
        blocks = np.full((n, F.BLOCK), 32, dtype=np.uint8)
        blocks.reshape(-1)[: size - start] = data[start:size]
    offsets = start + F.BLOCK * np.arange(n, dtype=np.int64)
    a = head[:start].ljust(F.BLOCK)[: F.BLOCK]
    return _Layout(a, blocks, offsets, start, "blocked", size)


def _line_layout(data: bytes, first_nl: int) -> _Layout:
    """Records ended by LF or CRLF: each line is one 1024-byte block (stripped of trailing
    blanks by ``dd conv=unblock``, or not); a longer line is one whole record, re-cut into
    1020-byte pieces so its 6-byte slots land where the blocked layout has them."""
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    pieces: list[bytes] = []
    offs: list[int] = []
    pos = 0
    for i, line in enumerate(lines):
        start = pos
        pos += len(line) + 1
        if line.endswith(b"\r"):
            line = line[:-1]
        if i == 0:
            a = line
            continue
        if len(line) <= F.BLOCK:
            pieces.append(line)
            offs.append(start)
        else:
            for j in range(0, len(line), 1020):
                pieces.append(line[j : j + 1020])
                offs.append(start + j)
    if len(a) > F.BLOCK:
        raise DemFormatError(0, "A record", f"{len(a)} bytes", "first line longer than a 1024-byte record")
    if not pieces:
        raise DemFormatError(len(data), "first B record", b"", "file ends after the A record")
    body = b"".join(p.ljust(F.BLOCK) for p in pieces)
    blocks = np.frombuffer(body, dtype=np.uint8).reshape(len(pieces), F.BLOCK)
    return _Layout(a.ljust(F.BLOCK), blocks, np.asarray(offs, dtype=np.int64), first_nl + 1, "lines", len(data))


# ----------------------------------------------------------------------------------------------
# A record


def _int(a: bytes, lo: int, hi: int, name: str, required: bool = True) -> int | None:
    try:
        v = F.int_field(a[lo:hi])
    except ValueError:
        raise DemFormatError(lo, name, a[lo:hi], "not an integer") from None
    if v is None and required:
        raise DemFormatError(lo, name, a[lo:hi], "blank")
    return v


def _real(a: bytes, lo: int, hi: int, name: str, required: bool = True) -> float | None:
    try:
        v = F.float_field(a[lo:hi])
    except ValueError:
        raise DemFormatError(lo, name, a[lo:hi], "not a number") from None
    if v is None and required:
        raise DemFormatError(lo, name, a[lo:hi], "blank")
    if v is not None and not math.isfinite(v):
        raise DemFormatError(lo, name, a[lo:hi], "not finite")
    return v


def _soft_int(a: bytes, lo: int, hi: int) -> int | None:
    """Informational tail fields: blank, junk or misplaced digits read as None."""
    try:
        return F.int_field(a[lo:hi])
    except ValueError:
        return None


def _text(a: bytes, lo: int, hi: int) -> str:
    return a[lo:hi].decode("latin-1").strip()


_DIGITS = re.compile(rb"\d+")


def _datums(a: bytes) -> tuple[int | None, int | None, int | None]:
    """(vertical, horizontal, offset of the horizontal digits) from bytes 888..891, or nearby.

    The standard puts the vertical datum in 888..889 and the horizontal datum in 890..891,
    right-justified. Some writers shifted the tail of the A record: SDTS2DEM v0.013 one byte
    later (``0 2 1`` ending at 888/890/892: suspect flag 0, vertical 2, horizontal 1), CDED
    three bytes earlier (``1 4`` ending at 886/888). There the standard columns hold a
    left-justified digit or blanks; we then look for the adjacent pair of I2 fields
    (vertical 1..3, horizontal 1..6) within three bytes of the standard place.
    """
    std = a[890:892]
    if re.fullmatch(rb" \d|\d\d|-\d", std):
        return _soft_int(a, 888, 890), int(std), 890
    tokens = [(m.end() - 1, int(m.group())) for m in _DIGITS.finditer(a, 883, 896)]
    for (e1, v1), (e2, v2) in zip(tokens, tokens[1:]):
        if e2 - e1 == 2 and 1 <= v1 <= 3 and 1 <= v2 <= 6 and abs(e2 - 891) <= 3:
            return v1, v2, e2 - 1
    return _soft_int(a, 888, 890), None, None


def _header(a: bytes, lay: _Layout) -> DemHeader:
    pattern = _int(a, 150, 156, "elevation pattern")
    if pattern not in (1, 4):
        raise DemFormatError(150, "elevation pattern", a[150:156], "not a USGS DEM (pattern code 1 expected)")
    system = _int(a, 156, 162, "planimetric system")
    if system not in PLANIMETRIC:
        raise DemFormatError(156, "planimetric system", a[156:162],
                             "supported: 0 geographic, 1 UTM, 2 State Plane")
    zone = _int(a, 162, 168, "zone", required=system != 0)
    params = tuple(_real(a, 168 + 24 * i, 192 + 24 * i, f"projection parameter {i + 1}", False) or 0.0
                   for i in range(15))
    gunits = _int(a, 528, 534, "ground units")
    if gunits not in GROUND_UNITS:
        raise DemFormatError(528, "ground units", a[528:534], "expected 0 radians, 1 feet, 2 metres, 3 arc-seconds")
    vunits = _int(a, 534, 540, "elevation units")
    if vunits not in (0, 1, 2):
        raise DemFormatError(534, "elevation units", a[534:540], "expected 1 feet or 2 metres")
    corners = tuple((_real(a, 546 + 48 * i, 570 + 48 * i, f"corner {i + 1} x"),
                     _real(a, 570 + 48 * i, 594 + 48 * i, f"corner {i + 1} y")) for i in range(4))
    res = (_real(a, 816, 828, "x resolution"), _real(a, 828, 840, "y resolution"),
           _real(a, 840, 852, "z resolution"))
    for i, name in enumerate(("x resolution", "y resolution", "z resolution")):
        if not res[i] > 0:
            raise DemFormatError(816 + 12 * i, name, a[816 + 12 * i : 828 + 12 * i], "must be positive")
    count = _int(a, 858, 864, "profile count")
    if count < 1:
        raise DemFormatError(858, "profile count", a[858:864], "must be at least 1")
    old = lay.data_start <= 864 or not a[864:1024].strip()
    vdatum, hdatum, hoff = (None, None, None) if old else _datums(a)
    return DemHeader(
        name=_text(a, 0, 40), free_text=_text(a, 40, 80), se_corner=_text(a, 109, 135),
        process_code=_text(a, 135, 136), origin_code=_text(a, 140, 144),
        dem_level=_soft_int(a, 144, 150), pattern=pattern, planimetric_system=system, zone=zone,
        projection_params=params, ground_units=gunits, elevation_units=vunits,
        sides=_soft_int(a, 540, 546), corners=corners,  # type: ignore[arg-type]
        elevation_min=_real(a, 738, 762, "minimum elevation", False),
        elevation_max=_real(a, 762, 786, "maximum elevation", False),
        rotation=_real(a, 786, 810, "rotation", False), accuracy_code=_soft_int(a, 810, 816),
        resolution=res,  # type: ignore[arg-type]
        profile_rows=_soft_int(a, 852, 858), profile_count=count, old_format=old,
        contour_interval=None if old else _soft_int(a, 864, 869),
        contour_interval_units=None if old else _soft_int(a, 869, 870),
        smallest_contour_interval=None if old else _soft_int(a, 870, 875),
        smallest_contour_interval_units=None if old else _soft_int(a, 875, 876),
        source_date=None if old else _soft_int(a, 876, 880),
        revision_date=None if old else _soft_int(a, 880, 884),
        inspection_flag="" if old else _text(a, 884, 885),
        validation_flag=None if old else _soft_int(a, 885, 886),
        suspect_void_flag=None if old else _soft_int(a, 886, 888),
        vertical_datum=vdatum, horizontal_datum=hdatum, horizontal_datum_offset=hoff,
        data_edition=None if old else _soft_int(a, 892, 896),
        percent_void=None if old else _soft_int(a, 896, 900),
        vertical_datum_shift=None if old else _soft_real(a, 908, 915),
        data_start=lay.data_start, layout=lay.kind,
    )


def _soft_real(a: bytes, lo: int, hi: int) -> float | None:
    try:
        return F.float_field(a[lo:hi])
    except ValueError:
        return None


def _source_crs(h: DemHeader) -> tuple[SourceCRS, int | None]:
    """SourceCRS of the *geotransform* (degrees for geographic files, as GDAL) and the EPSG code."""
    datum = HORIZONTAL_DATUMS.get(h.horizontal_datum or 0, "NAD27")  # GDAL's default: NAD27
    if h.horizontal_datum == -9:
        datum = "UNKNOWN"
    params = tuple(h.projection_params)
    if h.planimetric_system == 0:
        epsg = _GEOGRAPHIC_EPSG.get(datum)
        return SourceCRS("geographic", datum=datum, units="degree", epsg=epsg, params=params), epsg  # type: ignore[arg-type]
    if h.planimetric_system == 1:
        zone = h.zone or 0
        if not 1 <= abs(zone) <= 60:
            raise DemFormatError(162, "zone", zone, "UTM zone must be 1..60 (negative: south)")
        units = "metre" if h.ground_units == 2 else "us_foot" if h.ground_units == 1 else None
        if units is None:
            raise DemFormatError(528, "ground units", h.ground_units, "UTM needs metres (2) or feet (1)")
        epsg = _utm_epsg(datum, zone) if units == "metre" else None
        return SourceCRS("utm", datum=datum, units=units, zone=zone, epsg=epsg, params=params), epsg  # type: ignore[arg-type]
    units = "us_foot" if h.ground_units == 1 else "metre"
    crs = SourceCRS("stateplane", datum=datum, units=units, zone=h.zone, params=params)  # type: ignore[arg-type]
    epsg = epsg_of(crs)  # None for a zone that has no EPSG code in its unit
    return SourceCRS("stateplane", datum=datum, units=units, zone=h.zone, epsg=epsg, params=params), epsg  # type: ignore[arg-type]


def _utm_epsg(datum: str, zone: int) -> int | None:
    z, north = abs(zone), zone > 0
    if datum == "NAD27" and north and z <= 22:
        return 26700 + z
    if datum == "NAD83" and north and z <= 23:
        return 26900 + z
    if datum == "WGS84":
        return (32600 if north else 32700) + z
    if datum == "WGS72":
        return (32200 if north else 32300) + z
    return None


# ----------------------------------------------------------------------------------------------
# geometry (as GDAL's USGSDEM driver computes it)


def _geometry(h: DemHeader, first_x: float) -> tuple[int, tuple[float, ...]]:
    dx, dy, _ = h.resolution
    xs = [c[0] for c in h.corners]
    ys = [c[1] for c in h.corners]
    min_x, min_y = min(xs[0], xs[1]), min(ys[0], ys[3])
    max_y = max(ys[1], ys[2])
    if h.planimetric_system == 0:
        # ground units arc-seconds (radians converted); GDAL reports degrees
        div = 3600.0 if h.ground_units != 0 else math.pi / 180.0
        rows = int((max_y - min_y) / dy + 1.5)
        gt = ((min_x - dx / 2.0) / div, dx / div, 0.0, (max_y + dy / 2.0) / div, 0.0, -dy / div)
    else:
        # UTM / State Plane: y extents snapped to the post spacing, x from the first profile
        min_y = math.floor(min_y / dy) * dy
        max_y = math.ceil(max_y / dy) * dy
        rows = int((max_y - min_y) / dy + 1.5)
        gt = (first_x - dx / 2.0, dx, 0.0, max_y + dy / 2.0, 0.0, -dy)
    return rows, gt


# ----------------------------------------------------------------------------------------------
# B records

_HDR_CHARS = np.zeros(256, dtype=bool)
_HDR_CHARS[np.frombuffer(b" 0123456789+-.EeDd", dtype=np.uint8)] = True


def _walk(lay: _Layout, count: int, path: str) -> tuple[np.ndarray, np.ndarray]:
    """First block and post count of each profile, following the declared post counts.

    A loop per profile (cheap); a block that does not start with a B header (junk written
    after a profile) is skipped up to the next header carrying the expected column id.
    """
    nblocks = lay.blocks.shape[0]
    # the four I6 fields that open every block, parsed for all blocks at once (sentinels where
    # a block holds posts or junk); the loop below only looks them up
    heads = F.parse_fields_numpy(np.ascontiguousarray(lay.blocks[:, :24]).reshape(-1, 6)).reshape(-1, 4)
    starts = np.empty(count, dtype=np.int64)
    counts = np.empty(count, dtype=np.int64)
    k = 0
    first_col = None
    for i in range(count):
        if k >= nblocks:
            raise DemFormatError(lay.size, f"profile {i + 1} header", b"",
                                 f"file ends after {i} of {count} profiles", path)
        hdr = _b_ints(heads, k)
        if hdr is None:
            k2 = _resync(heads, k, nblocks, None if first_col is None else first_col + i)
            if k2 is None:
                raise DemFormatError(int(lay.offsets[k]), f"profile {i + 1} header", lay.blocks[k, :24].tobytes(),
                                     "not a B record header (row, column, posts, 1)", path)
            k = k2
            hdr = _b_ints(heads, k)
        row, col, m, _n = hdr  # type: ignore[misc]
        if first_col is None:
            first_col = col
        nb = 1 if m <= F.FIRST_BLOCK_ELEVATIONS else 1 + (m - F.FIRST_BLOCK_ELEVATIONS + 169) // 170
        if k + nb > nblocks:
            raise DemFormatError(lay.size, f"profile {i + 1} elevations", m,
                                 f"file ends inside profile {i + 1} ({m} posts declared)", path)
        starts[i] = k
        counts[i] = m
        k += nb
    return starts, counts


def _b_ints(heads: np.ndarray, k: int) -> tuple[int, int, int, int] | None:
    row, col, m, n = heads[k].tolist()
    # sentinels (blank, invalid) are negative, so this also rejects unparsable fields
    if n != 1 or m < 0 or row < 1 or col < 0:
        return None
    return row, col, m, n


def _resync(heads: np.ndarray, k: int, nblocks: int, col: int | None) -> int | None:
    for k2 in range(k + 1, min(nblocks, k + 65)):
        h = _b_ints(heads, k2)
        if h is not None and (col is None or h[1] == col):
            return k2
    return None


def _profile_reals(lay: _Layout, starts: np.ndarray, path: str) -> np.ndarray:
    """(n, 5) float64: first x, first y, local datum elevation, min, max of every profile."""
    raw = lay.blocks[starts, 24:144]
    ok = _HDR_CHARS[raw]
    if not ok.all():
        p, j = np.argwhere(~ok)[0]
        lo = 24 + (j // 24) * 24
        raise DemFormatError(int(lay.offsets[starts[p]]) + lo, f"profile {p + 1} header real",
                             bytes(lay.blocks[starts[p], lo : lo + 24]), "not a number", path)
    raw = raw.copy()
    raw[(raw == ord("D")) | (raw == ord("d"))] = ord("E")
    strs = raw.reshape(-1).view("S24")
    try:
        vals = strs.astype(np.float64)
    except ValueError:
        # a blank (min/max may be) or malformed field: one by one, blank -> NaN
        vals = np.empty(len(strs), dtype=np.float64)
        for idx, txt in enumerate(strs):
            try:
                vals[idx] = float(txt) if txt.strip() else np.nan
            except ValueError:
                p, j = divmod(idx, 5)
                raise DemFormatError(int(lay.offsets[starts[p]]) + 24 + 24 * j, f"profile {p + 1} header real",
                                     bytes(txt), "not a number", path) from None
    vals = vals.reshape(-1, 5)
    need = ~np.isfinite(vals[:, :3])  # first x, first y, datum elevation are required
    if need.any():
        p, j = np.argwhere(need)[0]
        names = ("first x", "first y", "local datum elevation")
        raise DemFormatError(int(lay.offsets[starts[p]]) + 24 + 24 * j, f"profile {p + 1} {names[j]}",
                             bytes(strs[p * 5 + j]), "blank or not finite", path)
    return vals


def _c_record(lay: _Layout, k: int) -> dict[str, int] | None:
    if k >= lay.blocks.shape[0]:
        return None
    s = lay.blocks[k, :60].tobytes()
    try:
        v = [F.int_field(s[6 * i : 6 * i + 6]) for i in range(10)]
    except ValueError:
        return None
    if v[0] not in (0, 1) or any(x is None for x in v):
        return None
    names = ("datum_stats_available", "datum_rmse_x", "datum_rmse_y", "datum_rmse_z", "datum_sample_size",
             "dem_stats_available", "dem_rmse_x", "dem_rmse_y", "dem_rmse_z", "dem_sample_size")
    return dict(zip(names, v))  # type: ignore[arg-type]


def _fill_numpy(lay: _Layout, starts, counts, tops, zoff, zres, out) -> int:
    """Parse and place every elevation; returns the flat slot index of the first bad one or -1."""
    total = int(counts.sum())
    first = starts * F.SLOTS_PER_BLOCK + F.HEADER_SLOTS
    cum = np.concatenate(([0], np.cumsum(counts)[:-1]))
    idx = np.repeat(first - cum, counts) + np.arange(total, dtype=np.int64)
    # gather only the slots that hold posts, then parse them in one pass
    slots6 = lay.blocks[:, : F.SLOTS_PER_BLOCK * 6].reshape(-1, 6)
    raw = F.parse_fields_numpy(slots6[idx])
    bad = raw <= F.BLANK
    if bad.any():
        return int(idx[np.argmax(bad)])
    prof = np.repeat(np.arange(len(counts)), counts)
    e = np.arange(total, dtype=np.int64) - np.repeat(cum, counts)
    rows = np.repeat(tops, counts) - e
    rows_n = out.shape[0]
    keep = (rows >= 0) & (rows < rows_n)
    vals = raw.astype(np.float64) * zres + np.repeat(zoff, counts)
    vals = vals.astype(np.float32)
    vals[raw == VOID] = np.nan
    out[rows[keep], prof[keep]] = vals[keep]
    return -1


def _slot_offset(lay: _Layout, flat: int) -> int:
    k, s = divmod(flat, F.SLOTS_PER_BLOCK)
    return int(lay.offsets[k]) + 6 * s


def _open_buffer(path: str) -> tuple[np.ndarray, int]:
    """The file's bytes as uint8 (memory-mapped when large enough, else read and padded with
    blanks to a whole block) and its size."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size >= 2 * F.BLOCK and Path(path).is_file():
                # map the file: blocked DEMs are parsed in place, no copy of the file's bytes
                flags = mmap.MAP_SHARED | getattr(mmap, "MAP_POPULATE", 0)
                mm = mmap.mmap(f.fileno(), size, flags=flags, prot=mmap.PROT_READ)
                return np.frombuffer(mm, dtype=np.uint8), size
            buf = np.empty(size + F.BLOCK, dtype=np.uint8)
            got = f.readinto(memoryview(buf)[:size])
            buf[got:] = 32
            return buf, got
    except (OSError, ValueError) as e:
        raise IngestError(f"{path}: cannot read: {getattr(e, 'strerror', None) or e}") from None


def read(path: str | os.PathLike, *, max_posts: int | None = None, native: bool | None = None) -> UsgsDem:
    """Read a USGS DEM file. See the module docstring.

    max_posts: refuse a header declaring more rows x profiles (default: this module's
        ``max_posts``). native: force (True) or forbid (False) the C++ kernel; default: use it
        when the extension provides it.
    """
    path = str(path)
    buf, got = _open_buffer(path)
    return _parse_checked(buf, got, path, max_posts, native)


def read_header(path: str | os.PathLike) -> DemHeader:
    """The A record alone (and the layout it was found in): for ``heightcast info`` on a file
    whose profiles may be damaged or missing."""
    path = str(path)
    try:
        data = Path(path).read_bytes()
    except OSError as e:
        raise IngestError(f"{path}: cannot read: {e.strerror}") from None
    buf = np.full(len(data) + F.BLOCK, 32, dtype=np.uint8)
    buf[: len(data)] = np.frombuffer(data, dtype=np.uint8)
    try:
        _magic(buf, len(data))
        return _header(*(lambda lay: (lay.a, lay))(_layout(buf, len(data))))
    except DemFormatError as e:
        raise DemFormatError(e.offset, e.field, e.value, e.reason, path) from None


def parse(data: bytes, *, path: str = "", max_posts: int | None = None, native: bool | None = None) -> UsgsDem:
    """``read`` on bytes already in memory."""
    buf = np.full(len(data) + F.BLOCK, 32, dtype=np.uint8)
    buf[: len(data)] = np.frombuffer(bytes(data), dtype=np.uint8)
    return _parse_checked(buf, len(data), path, max_posts, native)


def _parse_checked(buf: np.ndarray, size: int, path: str, max_posts: int | None,
                   native: bool | None) -> UsgsDem:
    limit = globals()["max_posts"] if max_posts is None else max_posts
    try:
        return _parse(buf, size, path, limit, native)
    except DemFormatError as e:
        if e.path is None and path:
            raise DemFormatError(e.offset, e.field, e.value, e.reason, path) from None
        raise


def _magic(data: np.ndarray, size: int) -> None:
    """GDAL's identification: pattern code 1 (or 4) at bytes 150..155, and no NUL bytes."""
    if size >= 864:
        head = data[: min(size, 1024)].tobytes()
        if b"\x00" in head or not re.fullmatch(rb" {5}[14]", head[150:156]):
            raise DemFormatError(150, "elevation pattern", head[150:156], "not a USGS DEM A record")


@dataclass
class _Plan:
    """Everything but the elevations: the A record, the georeference and where each profile's
    posts lie (``starts``: first block, ``counts``: posts, ``tops``: the row of its first,
    southern, post; ``zoff`` / ``zres``: metres = raw x zres + zoff)."""

    lay: _Layout
    header: DemHeader
    crs: SourceCRS
    epsg: int | None
    rows: int
    cols: int
    gt: tuple[float, ...]
    starts: np.ndarray
    counts: np.ndarray
    tops: np.ndarray
    zoff: np.ndarray
    zres: float
    first_y: np.ndarray
    datum_elevation: np.ndarray
    blocks: np.ndarray
    path: str

    def accuracy(self) -> dict[str, int] | None:
        """The type C record after the last profile, if any."""
        end = int(self.starts[-1]) + (1 if self.counts[-1] <= 146 else 1 + (int(self.counts[-1]) - 146 + 169) // 170)
        return _c_record(self.lay, end)


def _plan(data: np.ndarray, size: int, path: str, limit: int) -> _Plan:
    _magic(data, size)
    lay = _layout(data, size)
    h = _header(lay.a, lay)
    crs, epsg = _source_crs(h)
    # first x from the first block (GDAL takes it from the first profile)
    try:
        first_x = F.float_field(lay.blocks[0, 24:48].tobytes())
    except ValueError:
        first_x = None
    if first_x is None or not math.isfinite(first_x):
        raise DemFormatError(int(lay.offsets[0]) + 24, "profile 1 first x", lay.blocks[0, 24:48].tobytes(),
                             "not a number", path)
    rows, gt = _geometry(h, first_x)
    cols = h.profile_count
    if rows < 1 or rows > 10_000_000:
        raise DemFormatError(546, "corners", h.corners, f"they give {rows} rows", path)
    if rows * cols > limit:
        raise DemFormatError(858, "profile count", cols,
                             f"{rows} x {cols} = {rows * cols} posts exceeds the limit of {limit}", path)
    starts, counts = _walk(lay, cols, path)
    declared = int(counts.sum())
    if rows * cols > 16 * declared + 1_000_000:
        # refuse to amplify a small file into a huge, all-void grid
        raise DemFormatError(546, "corners", h.corners,
                             f"they give {rows} x {cols} posts but the profiles hold only {declared}", path)
    reals = _profile_reals(lay, starts, path)
    y0 = reals[:, 1]
    if h.planimetric_system == 0:
        y0 = y0 / (3600.0 if h.ground_units != 0 else math.pi / 180.0)
    y_min = gt[3] + (rows - 0.5) * gt[5]  # centre of the southern row
    gap = (y_min - y0) / gt[5] + 0.5
    if not np.isfinite(gap).all() or np.abs(gap).max() > 2**31 - 1:
        p = int(np.argmax(~np.isfinite(gap) | (np.abs(gap) > 2**31 - 1)))
        raise DemFormatError(int(lay.offsets[starts[p]]) + 48, f"profile {p + 1} first y", reals[p, 1],
                             "far outside the quad", path)
    lygap = np.trunc(gap).astype(np.int64)  # C's int(): truncation toward zero, as GDAL
    tops = rows - 1 - lygap  # row of each profile's first (southern) post
    zres = float(h.resolution[2])
    zoff = reals[:, 2].copy()
    if h.elevation_units == 1:  # feet -> metres, applied to raw x res + offset
        zres *= INTERNATIONAL_FOOT_M
        zoff *= INTERNATIONAL_FOOT_M
    return _Plan(lay, h, crs, epsg, rows, cols, tuple(float(v) for v in gt), starts, counts, tops, zoff, zres,
                 reals[:, 1], reals[:, 2], np.ascontiguousarray(lay.blocks), path)


def _fill(plan: _Plan, r0: int, r1: int, c0: int, c1: int, native: bool | None) -> np.ndarray:
    """float32 metres of rows r0:r1, profiles c0:c1 (NaN void): only those profiles' posts are
    parsed. Raises DemFormatError at the first bad post among them."""
    lay, sub = plan.lay, slice(c0, c1)
    starts, counts, zoff = plan.starts[sub], plan.counts[sub], plan.zoff[sub]
    tops = plan.tops[sub] - r0
    use_native = F.native_fill is not None if native is None else native
    # the C++ kernel writes every cell (NaN outside the profiles); numpy fills only the posts
    shape = (r1 - r0, c1 - c0)
    out = np.empty(shape, dtype=np.float32) if use_native else np.full(shape, np.nan, np.float32)
    if use_native and F.native_fill is None:
        raise IngestError("the C++ USGS DEM kernel is not built (ingest._geo.usgsdem_fill)")
    if use_native:
        bad = int(F.native_fill(plan.blocks, np.ascontiguousarray(starts), np.ascontiguousarray(counts),
                                np.ascontiguousarray(tops), np.ascontiguousarray(zoff), plan.zres, out))
    else:
        bad = _fill_numpy(lay, starts, counts, tops, zoff, plan.zres, out)
    if bad >= 0:
        blocks = plan.blocks
        off = _slot_offset(lay, bad)
        k, s = divmod(bad, F.SLOTS_PER_BLOCK)
        value = bytes(blocks[k, 6 * s : 6 * s + 6])
        p = int(np.searchsorted(starts, k, side="right") - 1)
        e = (bad - (int(starts[p]) * F.SLOTS_PER_BLOCK + F.HEADER_SLOTS))
        if off >= lay.size:
            reason = f"file ends at byte {lay.size}, inside profile {c0 + p + 1}"
        elif not value.strip():
            reason = "blank elevation"
        else:
            reason = "not an integer"
        raise DemFormatError(off, f"profile {c0 + p + 1} elevation {e + 1}", value, reason, plan.path)
    return out


def _parse(data: np.ndarray, size: int, path: str, limit: int, native: bool | None) -> UsgsDem:
    plan = _plan(data, size, path, limit)
    out = _fill(plan, 0, plan.rows, 0, plan.cols, native)
    return UsgsDem(out, plan.gt, plan.epsg, plan.crs, plan.header, plan.accuracy(), path,  # type: ignore[arg-type]
                   {"first_block": plan.starts, "posts": plan.counts, "first_y": plan.first_y,
                    "datum_elevation": plan.datum_elevation})


class UsgsDemLazyGrid(LazyGrid):
    """A USGS DEM as a ``LazyGrid`` (``ingest.lazygrid``): opening maps the file, reads the A
    record and indexes the profiles (where each one's posts lie: one pass over the block
    headers); ``read_window`` parses the posts of the window's profiles only (a profile is a
    column, so a window parses its columns from end to end and keeps its rows). Same values as
    ``read``. Pickles as its path. No post limit: memory goes with the window."""

    def __init__(self, path: str | os.PathLike, *, native: bool | None = None):
        self.path = self.source = str(path)
        self._native = native
        if not Path(self.path).is_file():
            raise IngestError(f"{self.path}: no such file")
        buf, size = _open_buffer(self.path)
        try:
            plan = _plan(buf, size, self.path, 1 << 62)
        except DemFormatError as e:
            if e.path is None:
                raise DemFormatError(e.offset, e.field, e.value, e.reason, self.path) from None
            raise
        self._plan = plan
        self.shape = (plan.rows, plan.cols)
        self.geotransform = plan.gt  # type: ignore[assignment]
        self.crs = plan.crs
        self.pixel_is_point = True
        self.nodata = VOID
        self.block_shape = (plan.rows, 1)  # a profile
        # the eager reader's header fields, without an elevation array (a read-only broadcast)
        shell = UsgsDem(np.broadcast_to(np.float32(np.nan), self.shape), plan.gt, plan.epsg, plan.crs,
                        plan.header, plan.accuracy(), self.path)
        self.header = header_dict(shell)

    def __getstate__(self):
        return {"path": self.path, "native": self._native}

    def __setstate__(self, state):
        self.__init__(state["path"], native=state["native"])

    def _read_raw(self, r0: int, r1: int, c0: int, c1: int) -> np.ndarray:
        return _fill(self._plan, r0, r1, c0, c1, self._native)

    def _to_metres(self, raw: np.ndarray) -> np.ndarray:
        return raw  # _fill gives metres
