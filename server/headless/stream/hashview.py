"""The viewer's URL-hash view, ``v=LON,LAT,H,DIST,AZ,EL,FOV`` (and ``p=o``), exactly as
``web/src/hash.ts`` ``parseHash`` reads it, and its place in the streaming frame.

- LON, LAT: the orbit target, WGS84 degrees; H: its height, metres; DIST: eye to target,
  metres (> 0); AZ: the eye's azimuth as links store it, degrees counter-clockwise from east
  (converted to a bearing, clockwise from north, by ``hash_azimuth``); EL: degrees above the
  horizontal; FOV: vertical field of view, degrees, in (0, 180).
- Numbers are read as JavaScript's ``Number`` reads them (so "" is 0 and "0x10" is 16, as in the
  viewer); a value the viewer would ignore (not 7 finite numbers, DIST <= 0, FOV outside (0, 180))
  raises ``ValueError`` naming it.
- Into the frame (``to_frame``): the target through the max-zoom window (``lonlat_to_texel``; no
  half-texel offset: the streaming frame's samples stand at texel centres), heights and the
  distance by the window's central-latitude ground scale (frames.ts ``viewFromGeo`` with
  ``surface: "voxel"``).
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from urllib.parse import unquote_plus

from .quadtree import Pyramid, lonlat_to_texel
from .view import ViewState

_DEC = re.compile(r"[+-]?(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")  # ASCII digits only, as JavaScript
_INT = re.compile(r"0(?:[xX][0-9a-fA-F]+|[oO][0-7]+|[bB][01]+)")
_WS = " \t\n\v\f\r\u00a0\u1680\u2000\u2001\u2002\u2003\u2004\u2005\u2006\u2007\u2008\u2009\u200a\u2028\u2029\u202f\u205f\u3000\ufeff"


def js_number(text: str) -> float:
    """JavaScript ``Number(text)`` for a string (NaN where it is not a number)."""
    s = text.strip(_WS)
    if s == "":
        return 0.0
    if _DEC.fullmatch(s):
        return float(s)
    if _INT.fullmatch(s):
        return float(int(s[2:], {"x": 16, "o": 8, "b": 2}[s[1].lower()]))
    if s in ("Infinity", "+Infinity"):
        return math.inf
    if s == "-Infinity":
        return -math.inf
    return math.nan


def hash_azimuth(deg: float) -> float:
    """hash.ts ``hashAzimuth``: counter-clockwise-from-east <-> bearing, within (-180, 180]."""
    a = math.fmod(90 - deg, 360)
    return a - 360 if a > 180 else a + 360 if a <= -180 else a


@dataclass(frozen=True)
class StreamView:
    """A view on the ground (the URL hash's frame, frames.ts ``GeoView``): target ``lon``/``lat``
    (degrees) and ``height`` (metres), eye-to-target ``distance`` (metres), ``azimuth`` (the
    eye's bearing from the target, degrees clockwise from north), ``elevation`` and ``fovy``
    (degrees), ``projection`` ("perspective" | "orthographic")."""

    lon: float
    lat: float
    height: float
    distance: float
    azimuth: float
    elevation: float
    fovy: float
    projection: str = "perspective"

    def to_frame(self, pyramid: Pyramid, exaggeration: float = 1.0) -> ViewState:
        """This view in the streaming frame of ``pyramid`` (max-zoom texels; heights x
        ``exaggeration``)."""
        x, y = lonlat_to_texel(pyramid.win, self.lon, self.lat)
        scale = exaggeration / pyramid.metres_per_texel
        return ViewState((x, y, self.height * scale), self.distance / pyramid.metres_per_texel,
                         self.azimuth, self.elevation, self.fovy, self.projection)


def parse_view(v: str, ortho: bool = False) -> StreamView:
    """The viewer's ``v=`` value (percent-decoded as URLSearchParams does) -> StreamView;
    ``ortho``: the hash's ``p=o``. Raises ValueError naming the value the viewer would ignore."""
    if not isinstance(v, str):
        raise ValueError(f"view must be a string LON,LAT,H,DIST,AZ,EL,FOV, got {v!r}")
    parts = unquote_plus(v).split(",")
    xs = [js_number(p) for p in parts]
    if len(xs) != 7 or not all(math.isfinite(x) for x in xs):
        raise ValueError(f"view must be 7 finite numbers LON,LAT,H,DIST,AZ,EL,FOV, got {v!r}")
    if not xs[3] > 0:
        raise ValueError(f"view distance (4th value) must be > 0 metres, got {parts[3]!r} in {v!r}")
    if not 0 < xs[6] < 180:
        raise ValueError(f"view fov (7th value) must be in (0, 180) degrees, got {parts[6]!r} in {v!r}")
    return StreamView(xs[0], xs[1], xs[2], xs[3], hash_azimuth(xs[4]), xs[5], xs[6],
                      "orthographic" if ortho else "perspective")
