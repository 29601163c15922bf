"""Export a terrain as a USD stage: a decimated, textured ``UsdGeom.Mesh`` in a local metric frame.

Frames:
- grid space: the source raster, x = column, y = row (row 0 north), heights metres;
- the stage: **east / north / up metres** around the dataset's centre, through GeographicLib's
  LocalCartesian (``ingest._geo.local_cartesian_forward``) on WGS84, origin (lat0, lon0, h0 = 0),
  so the terrain is true to scale, +z is up at the centre and z is about the height there (the
  earth's curvature lowers distant points: ~d²/2R, 3.9 m at 7 km). Heights go in as heights
  above the ellipsoid (the geoid offset over a dataset is near constant, so it does not matter
  in a local frame). Grids without a georeference (``SourceCRS(system="local")``) use their
  ground metres directly.
  The stage authors ``upAxis = Z`` and ``metersPerUnit = 1`` (usd-core's fallbacks are Y and cm).

The mesh: ``subdivisionScheme = none``, ``orientation = rightHanded`` (counter-clockwise seen
from above), vertex normals, ``primvars:st`` (s east, t north, each post at its texel's centre),
a vertex ``displayColor`` (linear RGB) from the colour image, the extent authored, and a
``UsdPreviewSurface`` material whose ``diffuseColor`` reads a ``UsdUVTexture`` of the colour
image (a PNG written with OpenImageIO), bound with ``MaterialBindingAPI``.

Decimation is ``usdexport.decimate`` (exact-error RTIN over a rectangle of (2^k + 1)² blocks);
voids are holes. The reported ``max_error_m`` is in the DEM's metres, before vertical
exaggeration, over every post the mesh covers, with the mesh taken linear over each triangle in
grid space. Vertices sit on the DEM's posts at the DEM's height, except clip points on the last
row and column of the (void-cropped) grid, whose height is their triangle's plane, within
``max_error_m`` of the DEM. From a tile set the DEM is the mosaic (Web Mercator posts, Terrarium
heights), so the error is measured against that, not against the files ingested.
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import OpenImageIO as oiio
from pxr import Kind, Sdf, Usd, UsdGeom, UsdShade, UsdUtils, Vt

from ingest import _geo
from ingest.colour import apply_ramp
from ingest.errors import IngestError, UnsupportedInputError
from ingest.grid import Grid
from ingest.pyramid import finest_zoom_that_fits
from ingest.reproject import source_to_lonlat
from ingest.sources import open_grid
from ingest.tileset import TileSet
from ingest.units import WEB_MERCATOR_RADIUS_M as WEB_MERCATOR_RADIUS
from ingest.units import WGS84_A_M as WGS84_A
from ingest.units import WGS84_F

from . import decimate

DEFAULT_MAX_VERTICES = 100_000
"""Vertex budget when neither ``max_vertices`` nor ``max_error`` is given."""
AUTO_ZOOM_MAX_POSTS = 1 << 22
"""A tile set without ``zoom`` exports its deepest zoom whose mosaic has at most this many posts
(and at most ``POSTS_PER_VERTEX`` x the vertex budget: ``auto_zoom_posts``)."""
POSTS_PER_VERTEX = 16
"""Posts of the source mosaic per mesh vertex the decimation may choose from (a tile set of any size
is read at the zoom that fits its vertex budget, so memory follows the budget, not the set)."""
MAX_PADDED_POSTS = 4097 * 4097
"""Largest padded decimation grid (posts, ``decimate.padded_shape``): 3073² took 1.4 GB peak and
6 s CPU here (a 3000² DEM), so this is ~2.5 GB."""
SUFFIXES = (".usdz", ".usda", ".usdc", ".usd")


class UsdExportError(IngestError):
    """A bad export request (unknown suffix, bad exaggeration, empty terrain)."""


@dataclass(frozen=True)
class ExportReport:
    """What ``export_usd`` wrote.

    path: the file written (.usdz, .usda, .usdc or .usd).
    source: what was exported (the input file, or the tile set folder and zoom as "FOLDER zZ").
    texture: the colour PNG next to a .usda/.usdc (inside a .usdz: its name in the package).
    vertices, triangles: mesh size.
    max_error_m: the largest vertical error achieved, DEM metres (before exaggeration), exact
        over every post the mesh covers.
    threshold_m: the split threshold used (metres); max_error_m <= threshold_m.
    origin: (lat0 degrees, lon0 degrees, h0 metres) of the local frame on WGS84; None for a
        grid without georeference.
    extent: ((xmin, ymin, zmin), (xmax, ymax, zmax)) stage metres (east, north, up).
    grid_shape: (rows, cols) posts that were decimated (after cropping void margins).
    window: (row0, col0) of the decimated grid in the input raster (its void margins cropped);
        ``primvars:st`` maps post (r, c) of that grid to ((c + 0.5) / cols, 1 - (r + 0.5) / rows).
    dropped_posts: valid posts no triangle covers (each triangle around them touched a void).
    exaggeration: the vertical factor applied to heights.
    seconds: wall time of the export.
    timings: seconds per stage: load (read / mosaic + colour), decimate, frame (LocalCartesian,
        normals, colours), write (texture + stage), package (usdz only).
    """

    path: Path
    source: str
    texture: str
    vertices: int
    triangles: int
    max_error_m: float
    threshold_m: float
    origin: tuple[float, float, float] | None
    extent: tuple[tuple[float, float, float], tuple[float, float, float]]
    grid_shape: tuple[int, int]
    window: tuple[int, int]
    dropped_posts: int
    exaggeration: float
    seconds: float
    timings: dict[str, float]

    def to_json(self) -> dict:
        d = dict(self.__dict__)
        d["path"] = str(self.path)
        return d


@dataclass(frozen=True)
class Terrain:
    """A height raster, its colour image and a map from its posts to the local frame.

    heights: float32 (rows, cols) metres, north-up, NaN void.
    colour: uint8 (rows, cols, 4) sRGB, the texture (one texel per post).
    to_local: (rows, cols, heights_m) -> (east, north, up) float64 stage metres, for post indices.
    origin: (lat0, lon0, h0) or None.
    source: a description for the stage's metadata.
    """

    heights: np.ndarray
    colour: np.ndarray
    to_local: object
    origin: tuple[float, float, float] | None
    source: str


# ---------------------------------------------------------------------------------------------
# Inputs

def _ramp_colour(heights: np.ndarray) -> np.ndarray:
    """Colour image (uint8 RGBA, alpha 0 on voids) of heights through ``ingest.colour``'s ``terrain`` ramp."""
    valid = np.isfinite(heights)
    lo = float(np.nanmin(heights)) if valid.any() else 0.0
    hi = float(np.nanmax(heights)) if valid.any() else 1.0
    rgb = apply_ramp(heights, "terrain", lo, hi)
    out = np.empty(heights.shape + (4,), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb), 0, 255)
    out[..., 3] = np.where(valid, 255, 0)
    return out


def _local_cartesian(lat0: float, lon0: float, lat, lon, h):
    """WGS84 geodetic (degrees, metres) -> east, north, up metres at (lat0, lon0, 0)."""
    f64 = lambda a: np.ascontiguousarray(np.asarray(a, dtype=np.float64).ravel())  # noqa: E731
    e, n, u = _geo.local_cartesian_forward(lat0, lon0, 0.0, f64(lat), f64(lon), f64(h), WGS84_A, WGS84_F)
    return np.asarray(e), np.asarray(n), np.asarray(u)


def terrain_from_grid(grid: Grid, exaggeration: float = 1.0) -> Terrain:
    """A Terrain from a reader's Grid: posts at pixel centres of the geotransform."""
    h = np.asarray(grid.elevation, dtype=np.float32)
    gt = grid.geotransform
    rows, cols = h.shape

    def to_source(r, c):
        r = np.asarray(r, np.float64) + 0.5
        c = np.asarray(c, np.float64) + 0.5
        return gt[0] + c * gt[1] + r * gt[2], gt[3] + c * gt[4] + r * gt[5]

    xc, yc = to_source((rows - 1) / 2.0, (cols - 1) / 2.0)
    if grid.crs.system == "local":
        def to_local(r, c, z):
            x, y = to_source(r, c)
            return x - xc, y - yc, np.asarray(z, np.float64) * exaggeration
        origin = None
    else:
        lon0, lat0 = (float(v) for v in source_to_lonlat(grid.crs, xc, yc))

        def to_local(r, c, z):
            lon, lat = source_to_lonlat(grid.crs, *to_source(r, c))
            return _local_cartesian(lat0, lon0, lat, lon, np.asarray(z, np.float64) * exaggeration)
        origin = (lat0, lon0, 0.0)
    return Terrain(heights=h, colour=_ramp_colour(h), to_local=to_local, origin=origin,
                   source=grid.source or "grid")


def auto_zoom_posts(max_vertices: int | None) -> int:
    """The most posts a tile set's automatic zoom may have for a vertex budget: min(AUTO_ZOOM_MAX_POSTS,
    POSTS_PER_VERTEX x max_vertices) (no budget: AUTO_ZOOM_MAX_POSTS)."""
    if max_vertices is None:
        return AUTO_ZOOM_MAX_POSTS
    return int(min(AUTO_ZOOM_MAX_POSTS, POSTS_PER_VERTEX * max(int(max_vertices), 1)))


def terrain_from_tileset(tileset, zoom: int | None = None, exaggeration: float = 1.0,
                         max_posts: int | None = None) -> Terrain:
    """A Terrain from a tile set's mosaic at ``zoom`` (default: the finest zoom whose mosaic has at
    most ``max_posts`` posts, default AUTO_ZOOM_MAX_POSTS; only that zoom's tiles are read): Web
    Mercator posts."""
    if zoom is None:
        z = finest_zoom_that_fits(tileset, None, max_texels=AUTO_ZOOM_MAX_POSTS if max_posts is None else max_posts)
    else:
        z = int(zoom)
    heights, colour, (xmin, ymin, xmax, ymax) = tileset.mosaic(z)
    rows, cols = heights.shape
    dx = (xmax - xmin) / cols
    dy = (ymax - ymin) / rows

    def lonlat(r, c):
        x = xmin + (np.asarray(c, np.float64) + 0.5) * dx
        y = ymax - (np.asarray(r, np.float64) + 0.5) * dy
        lon = np.degrees(x / WEB_MERCATOR_RADIUS)
        lat = np.degrees(np.arctan(np.sinh(y / WEB_MERCATOR_RADIUS)))
        return lon, lat

    valid = np.isfinite(heights)
    if valid.any():
        rr = np.flatnonzero(valid.any(axis=1))
        cc = np.flatnonzero(valid.any(axis=0))
        lon0, lat0 = lonlat((rr[0] + rr[-1]) / 2.0, (cc[0] + cc[-1]) / 2.0)
    else:
        lon0, lat0 = lonlat((rows - 1) / 2.0, (cols - 1) / 2.0)
    lon0, lat0 = float(lon0), float(lat0)

    def to_local(r, c, hz):
        lon, lat = lonlat(r, c)
        return _local_cartesian(lat0, lon0, lat, lon, np.asarray(hz, np.float64) * exaggeration)

    colour = np.array(colour, np.uint8)
    colour[~valid, 3] = 0
    return Terrain(heights=heights.astype(np.float32), colour=colour, to_local=to_local,
                   origin=(lat0, lon0, 0.0), source=f"{tileset.folder} z{z}")


def load_terrain(source, *, zoom: int | None = None, exaggeration: float = 1.0,
                 max_posts: int | None = None) -> Terrain:
    """A Terrain from a Grid, a TileSet, a tile set folder or any file ``ingest.sources`` reads
    (a tile set at ``zoom``, else its finest zoom of at most ``max_posts`` posts)."""
    if isinstance(source, Grid):
        return terrain_from_grid(source, exaggeration)
    if hasattr(source, "mosaic") and hasattr(source, "maxzoom"):
        return terrain_from_tileset(source, zoom, exaggeration, max_posts)
    path = Path(source)
    if path.is_dir():
        return terrain_from_tileset(TileSet(path), zoom, exaggeration, max_posts)
    if not path.is_file():
        raise UnsupportedInputError(f"no such file or tile set folder: {path}")
    return terrain_from_grid(open_grid(path), exaggeration)


def _crop(heights: np.ndarray) -> tuple[slice, slice]:
    """Rows and columns spanning the valid posts (void margins carry nothing)."""
    valid = np.isfinite(heights)
    if not valid.any():
        raise UsdExportError("the terrain has no valid heights (every post is void)")
    rr = np.flatnonzero(valid.any(axis=1))
    cc = np.flatnonzero(valid.any(axis=0))
    return slice(int(rr[0]), int(rr[-1]) + 1), slice(int(cc[0]), int(cc[-1]) + 1)


# ---------------------------------------------------------------------------------------------
# Writing

def write_png(path: Path, rgba: np.ndarray) -> None:
    """Write uint8 (rows, cols, 4) as a PNG with OpenImageIO (row 0 at the top)."""
    rgba = np.ascontiguousarray(rgba, dtype=np.uint8)
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise UsdExportError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    spec = oiio.ImageSpec(rgba.shape[1], rgba.shape[0], rgba.shape[2], "uint8")
    spec.attribute("png:compressionLevel", 3)  # the texture is small; favour speed
    if not out.open(str(path), spec) or not out.write_image(rgba):
        msg = out.geterror()
        out.close()
        raise UsdExportError(f"OpenImageIO failed writing {path}: {msg}")
    out.close()


def _srgb_to_linear(c: np.ndarray) -> np.ndarray:
    c = np.asarray(c, np.float64) / 255.0
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def _upward(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Triangles counter-clockwise seen from +z in the stage frame (right-handed, normals up).

    The decimator orders them for a north-up grid; a south-up or mirrored geotransform turns
    them over in east/north, so check in the frame itself.
    """
    p = points.astype(np.float64)
    a, b, c = p[tris[:, 0]], p[tris[:, 1]], p[tris[:, 2]]
    z = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    flip = z < 0
    if not flip.any():
        return tris
    out = tris.copy()
    out[flip, 1], out[flip, 2] = tris[flip, 2], tris[flip, 1]
    return out


def _vertex_normals(points: np.ndarray, tris: np.ndarray) -> np.ndarray:
    """Area-weighted unit vertex normals (float32) of a counter-clockwise mesh."""
    p0, p1, p2 = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
    fn = np.cross(p1 - p0, p2 - p0)  # length = 2 * area: area weighting for free
    n = np.zeros_like(points)
    for k in range(3):
        for j in range(3):
            n[:, k] += np.bincount(tris[:, j], weights=fn[:, k], minlength=points.shape[0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    length[length == 0] = 1.0
    return (n / length).astype(np.float32)


def _write_stage(layer_path: Path, texture_name: str, points: np.ndarray, tris: np.ndarray,
                 st: np.ndarray, display: np.ndarray, normals: np.ndarray, metadata: dict) -> None:
    # In memory, then exported: no clash with a layer of that name already open in this process.
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Terrain")
    stage.SetDefaultPrim(root.GetPrim())
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)

    mesh = UsdGeom.Mesh.Define(stage, "/Terrain/Mesh")
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateDoubleSidedAttr(False)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(tris.shape[0], 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(tris.ravel(), np.int32)))
    lo, hi = points.min(axis=0), points.max(axis=0)
    mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([lo, hi]).astype(np.float32)))
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(normals))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
    primvars = UsdGeom.PrimvarsAPI(mesh)
    primvars.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
        Vt.Vec2fArray.FromNumpy(st))
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(display))

    UsdGeom.Scope.Define(stage, "/Terrain/Looks")
    material = UsdShade.Material.Define(stage, "/Terrain/Looks/TerrainMaterial")
    surface = UsdShade.Shader.Define(stage, "/Terrain/Looks/TerrainMaterial/PreviewSurface")
    surface.CreateIdAttr("UsdPreviewSurface")
    surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(0.9)
    surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
    material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
    reader = UsdShade.Shader.Define(stage, "/Terrain/Looks/TerrainMaterial/StReader")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
    reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)
    texture = UsdShade.Shader.Define(stage, "/Terrain/Looks/TerrainMaterial/ColourTexture")
    texture.CreateIdAttr("UsdUVTexture")
    texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./" + texture_name))
    texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(reader.ConnectableAPI(), "result")
    texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
    texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
    texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
    texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
    surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(
        texture.ConnectableAPI(), "rgb")
    UsdShade.MaterialBindingAPI.Apply(mesh.GetPrim()).Bind(material)

    stage.GetRootLayer().customLayerData = {"heightcast": json.dumps(metadata, sort_keys=True)}
    if not stage.GetRootLayer().Export(str(layer_path)):
        raise UsdExportError(f"USD could not write {layer_path}")


def export_usd(input_path_or_tileset, out_path, *, max_vertices: int | None = None,
               max_error: float | None = None, exaggeration: float = 1.0,
               zoom: int | None = None) -> ExportReport:
    """Export a terrain to ``out_path`` (.usdz packaged with UsdUtils; .usda / .usdc / .usd layers).

    input_path_or_tileset: a tile set folder or ``TileSet`` (its mosaic at ``zoom``; by default
        the deepest zoom that fits the vertex budget, ``auto_zoom_posts(max_vertices)`` posts), a file
        ``ingest.sources.open_grid`` reads, or a ``Grid``.
    max_vertices / max_error (metres): the decimation budget and/or bound (see
        ``usdexport.decimate.simplify``); with neither, a budget of ``DEFAULT_MAX_VERTICES``.
    exaggeration: vertical factor applied to heights in the stage (errors stay in DEM metres).
    A .usda/.usdc is written with its texture beside it as ``<stem>_colour.png``.
    """
    t0 = time.perf_counter()
    out = Path(out_path)
    suffix = out.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsdExportError(f"unknown USD suffix {out.suffix!r} in {out}; use one of {', '.join(SUFFIXES)}")
    if not (math.isfinite(exaggeration) and exaggeration > 0):
        raise UsdExportError(f"exaggeration must be a positive number, got {exaggeration}")
    if max_vertices is None and max_error is None:
        max_vertices = DEFAULT_MAX_VERTICES

    timings: dict[str, float] = {}
    mark = [t0]

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = now - mark[0]
        mark[0] = now

    terrain = load_terrain(input_path_or_tileset, zoom=zoom, exaggeration=exaggeration,
                           max_posts=auto_zoom_posts(max_vertices))
    lap("load")
    rs, cs = _crop(terrain.heights)
    heights = terrain.heights[rs, cs]
    colour = terrain.colour[rs, cs]
    if min(heights.shape) < 2:
        raise UsdExportError(
            f"the terrain's valid posts span {heights.shape[0]} x {heights.shape[1]} (rows x columns): "
            f"a mesh needs at least 2 of each (a single profile or row has no area)")
    ph, pw, _tile = decimate.padded_shape(*heights.shape)
    if ph * pw > MAX_PADDED_POSTS:
        raise UsdExportError(
            f"a grid of {heights.shape[0]} x {heights.shape[1]} posts needs a {ph} x {pw} decimation grid, "
            f"over the limit of {MAX_PADDED_POSTS} posts: export a tile set at a lower --zoom")
    mesh = decimate.simplify(heights, max_error=max_error, max_vertices=max_vertices)
    if mesh.triangles.shape[0] == 0:
        raise UsdExportError("the terrain has no triangle without a void (every post is next to one)")
    lap("decimate")

    rows, cols = heights.shape
    e, n, u = terrain.to_local(mesh.rows + rs.start, mesh.cols + cs.start, mesh.heights)
    points = np.stack([e, n, u], axis=1).astype(np.float32)
    st = np.stack([(mesh.cols + 0.5) / cols, 1.0 - (mesh.rows + 0.5) / rows], axis=1).astype(np.float32)
    display = _srgb_to_linear(colour[mesh.rows, mesh.cols, :3]).astype(np.float32)
    triangles = _upward(points, mesh.triangles)
    normals = _vertex_normals(points.astype(np.float64), triangles)
    lap("frame")

    texture_name = (out.stem + "_colour.png") if suffix != ".usdz" else "colour.png"
    metadata = {
        "source": terrain.source,
        "origin_lat_lon_h": terrain.origin,
        "frame": "local east/north/up metres (GeographicLib LocalCartesian, WGS84)"
        if terrain.origin else "local metres (no georeference)",
        "max_error_m": mesh.max_error,
        "threshold_m": mesh.threshold,
        "exaggeration": exaggeration,
        "grid_shape": [rows, cols],
        "window": [rs.start, cs.start],
        "vertices": mesh.vertex_count,
        "dropped_posts": mesh.dropped_posts,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".usdz":
        with tempfile.TemporaryDirectory(prefix="heightcast-usd-") as tmp:
            layer = Path(tmp) / (out.stem + ".usdc")
            write_png(Path(tmp) / texture_name, colour)
            _write_stage(layer, texture_name, points, triangles, st, display, normals, metadata)
            lap("write")
            # Packaged beside the target, then renamed: a reader never sees half a package.
            partial = Path(tmp) / out.name
            # The ARKit variant: one usdc root layer and its textures, what Quick Look accepts.
            if not UsdUtils.CreateNewARKitUsdzPackage(Sdf.AssetPath(str(layer)), str(partial)):
                raise UsdExportError(f"UsdUtils could not package {out}")
            staged = out.with_name(f".{out.name}.partial")
            try:
                shutil.copyfile(partial, staged)
                staged.replace(out)
            finally:
                staged.unlink(missing_ok=True)
            lap("package")
    else:
        write_png(out.with_name(texture_name), colour)
        _write_stage(out, texture_name, points, triangles, st, display, normals, metadata)
        lap("write")

    lo, hi = points.min(axis=0), points.max(axis=0)
    return ExportReport(
        path=out, source=terrain.source, texture=texture_name, vertices=mesh.vertex_count,
        triangles=int(mesh.triangles.shape[0]),
        max_error_m=mesh.max_error, threshold_m=mesh.threshold, origin=terrain.origin,
        extent=(tuple(float(v) for v in lo), tuple(float(v) for v in hi)), grid_shape=(rows, cols),
        window=(rs.start, cs.start),
        dropped_posts=mesh.dropped_posts, exaggeration=float(exaggeration),
        seconds=time.perf_counter() - t0, timings=timings)
