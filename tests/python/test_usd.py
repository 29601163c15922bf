"""usdexport.terrain.export_usd: the San Francisco North quad as a usdz, opened and checked with pxr.

Referees: pxr itself (stage metadata, schema queries, UsdValidation), PROJ through pyproj (the
local east/north/up frame back to geodetic, and the quad's UTM posts to the earth-centred frame
for true-scale distances), matplotlib's triangulation interpolator (mesh height at every post)
and OpenImageIO (the packaged texture).
"""
from __future__ import annotations

import json
import zipfile

import numpy as np
import OpenImageIO as oiio
import pytest

from matplotlib.tri import LinearTriInterpolator, Triangulation
from pxr import Usd, UsdGeom, UsdShade, UsdValidation
from pyproj import Geod, Transformer

from ingest.crs import SourceCRS
from ingest.errors import IngestError
from ingest.grid import Grid
from ingest.reproject import sample_bilinear
from tests.python._sfnorth import sf_grid_named
from usdexport import terrain as usd
from usdexport.terrain import export_usd

BOUND_M = 2.0


@pytest.fixture(scope="module")
def sf_grid(usgsdem_dir) -> Grid:
    return sf_grid_named(usgsdem_dir)


@pytest.fixture(scope="module")
def sf_usdz(sf_grid, tmp_path_factory):
    out = tmp_path_factory.mktemp("usd") / "sf.usdz"
    report = export_usd(sf_grid, out, max_error=BOUND_M)
    return out, report


def _mesh(stage) -> UsdGeom.Mesh:
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 1
    return meshes[0]


def _read(path):
    """(stage, points float64 (V, 3), triangles (T, 3), st (V, 2), custom metadata)."""
    stage = Usd.Stage.Open(str(path))
    mesh = _mesh(stage)
    points = np.array(mesh.GetPointsAttr().Get(), dtype=np.float64)
    counts = np.array(mesh.GetFaceVertexCountsAttr().Get())
    assert (counts == 3).all()
    tris = np.array(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
    st = np.array(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get(), dtype=np.float64)
    meta = json.loads(stage.GetRootLayer().customLayerData["heightcast"])
    return stage, points, tris, st, meta


def _enu_to_geodetic(origin, points):
    """Local east/north/up metres at (lat0, lon0, h0) on WGS84 -> (lon, lat, h), by PROJ."""
    lat0, lon0, h0 = origin
    x0, y0, z0 = Transformer.from_crs(4979, 4978, always_xy=True).transform(lon0, lat0, h0)
    phi, lam = np.radians(lat0), np.radians(lon0)
    east = np.array([-np.sin(lam), np.cos(lam), 0.0])
    north = np.array([-np.sin(phi) * np.cos(lam), -np.sin(phi) * np.sin(lam), np.cos(phi)])
    up = np.array([np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)])
    ecef = np.array([x0, y0, z0]) + points[:, :1] * east + points[:, 1:2] * north + points[:, 2:] * up
    return Transformer.from_crs(4978, 4979, always_xy=True).transform(ecef[:, 0], ecef[:, 1], ecef[:, 2])


def _posts(st, meta):
    """Post (row, col) of each vertex in the input raster, from primvars:st and the window."""
    rows, cols = meta["grid_shape"]
    r0, c0 = meta["window"]
    col = st[:, 0] * cols - 0.5
    row = (1.0 - st[:, 1]) * rows - 0.5
    assert np.abs(col - np.rint(col)).max() < 1e-3 and np.abs(row - np.rint(row)).max() < 1e-3
    return np.rint(row).astype(int) + r0, np.rint(col).astype(int) + c0


def test_package_opens_with_z_up_metres_and_a_textured_mesh(sf_usdz, sf_grid):
    out, report = sf_usdz
    stage = Usd.Stage.Open(str(out))
    # Authored explicitly, not usd-core's fallbacks (Y, centimetres).
    assert stage.HasAuthoredMetadata("upAxis") and stage.HasAuthoredMetadata("metersPerUnit")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetDefaultPrim().GetPath() == "/Terrain"
    mesh = _mesh(stage)
    assert mesh.GetSubdivisionSchemeAttr().HasAuthoredValue()
    assert mesh.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
    assert mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.rightHanded
    points = np.array(mesh.GetPointsAttr().Get())
    assert points.shape == (report.vertices, 3)
    # The authored extent is the points' bounds, as the Boundable computation gives it.
    extent = np.array(mesh.GetExtentAttr().Get())
    computed = np.array(UsdGeom.Boundable.ComputeExtentFromPlugins(mesh, Usd.TimeCode.Default()))
    np.testing.assert_allclose(extent, computed, atol=1e-3)
    np.testing.assert_allclose(extent, [points.min(0), points.max(0)], atol=1e-3)
    primvars = UsdGeom.PrimvarsAPI(mesh)
    st = primvars.GetPrimvar("st")
    assert st.GetInterpolation() == UsdGeom.Tokens.vertex and len(st.Get()) == report.vertices
    assert st.GetTypeName().role == "TextureCoordinate"
    colour = mesh.GetDisplayColorPrimvar()
    assert colour.GetInterpolation() == UsdGeom.Tokens.vertex and len(colour.Get()) == report.vertices
    c = np.array(colour.Get())
    assert ((c >= 0) & (c <= 1)).all() and c.std(axis=0).max() > 0.05  # a ramp, not one flat colour

    # Material: UsdPreviewSurface <- UsdUVTexture <- UsdPrimvarReader_float2("st"), bound to the mesh.
    material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
    assert material
    surface = material.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    diffuse = surface.GetInput("diffuseColor")
    (tex_src,) = diffuse.GetConnectedSources()[0]
    texture = UsdShade.Shader(tex_src.source.GetPrim())
    assert texture.GetIdAttr().Get() == "UsdUVTexture"
    (st_src,) = texture.GetInput("st").GetConnectedSources()[0]
    reader = UsdShade.Shader(st_src.source.GetPrim())
    assert reader.GetIdAttr().Get() == "UsdPrimvarReader_float2"
    assert reader.GetInput("varname").Get() == "st"
    asset = texture.GetInput("file").Get()
    assert asset.resolvedPath and "[" in asset.resolvedPath  # resolved inside the package

    # The texture is inside the package, after the root layer, and is the grid's colour image.
    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        assert names[0].endswith(".usdc") and report.texture in names
        png = z.read(report.texture)
    tmp = out.with_name("unpacked.png")
    tmp.write_bytes(png)
    buf = oiio.ImageBuf(str(tmp))
    img = buf.get_pixels(oiio.UINT8)
    assert img.shape == report.grid_shape + (4,)
    r0, c0 = report.window
    window = sf_grid.elevation[r0:r0 + img.shape[0], c0:c0 + img.shape[1]]
    # Voids are transparent in the texture, data opaque.
    assert ((img[..., 3] == 0) == np.isnan(window)).all()
    # st puts every vertex on its own texel (t up, image row 0 at the top), whose colour is the
    # vertex displayColor (linear) back in sRGB.
    st_v = np.array(st.Get(), dtype=np.float64)
    tr = np.rint((1.0 - st_v[:, 1]) * img.shape[0] - 0.5).astype(int)
    tc = np.rint(st_v[:, 0] * img.shape[1] - 0.5).astype(int)
    assert (img[tr, tc, 3] == 255).all()
    lin = c.astype(np.float64)
    srgb = np.where(lin <= 0.0031308, lin * 12.92, 1.055 * lin ** (1 / 2.4) - 0.055) * 255.0
    assert np.abs(srgb - img[tr, tc, :3]).max() < 0.6


def test_vertices_sit_on_the_dem_and_the_frame_is_true_to_scale(sf_usdz, sf_grid):
    out, report = sf_usdz
    _, points, tris, st, meta = _read(out)
    lon, lat, h = _enu_to_geodetic(meta["origin_lat_lon_h"], points)
    row, col = _posts(st, meta)
    dem = sf_grid.elevation[row, col].astype(np.float64)
    assert np.isfinite(dem).all()  # no vertex on a void
    # Every vertex height is the DEM's at its post (float32 points: millimetres), except clip
    # points on the window's last row or column: there it is the clipped triangle's plane,
    # within the reported error of the DEM (usdexport.decimate: padding is "don't care").
    rows, cols = meta["grid_shape"]
    r0, c0 = meta["window"]
    far_edge = (row == r0 + rows - 1) | (col == c0 + cols - 1)
    assert np.abs(h - dem)[~far_edge].max() <= 0.01
    assert np.abs(h - dem).max() <= report.max_error_m + 0.01

    # Where on earth: PROJ's NAD27 -> WGS84 for the posts (no NADCON grids here: a few metres).
    gt = sf_grid.geotransform
    x = gt[0] + (col + 0.5) * gt[1]
    y = gt[3] + (row + 0.5) * gt[5]
    plon, plat = Transformer.from_crs(26710, 4326, always_xy=True).transform(x, y)
    _, _, dist = Geod(ellps="WGS84").inv(lon, lat, plon, plat)
    assert np.max(dist) < 20.0

    # True to scale: chords between far-apart vertices equal PROJ's chords between the posts in
    # the earth-centred frame of NAD27 (a datum shift is a translation: chords survive it).
    # Plain UTM metres would be off by the grid scale factor, ~3.7e-4 here (5 m over 14 km).
    cart = Transformer.from_pipeline(
        "+proj=pipeline +step +inv +proj=utm +zone=10 +ellps=clrk66 +step +proj=cart +ellps=clrk66")
    ex, ey, ez = cart.transform(x, y, dem)
    ecef = np.stack([ex, ey, ez], axis=1)
    rng = np.random.default_rng(0)
    i = rng.integers(0, len(points), 400)
    j = rng.integers(0, len(points), 400)
    far = np.linalg.norm(points[i] - points[j], axis=1) > 5000.0
    i, j = i[far], j[far]
    mesh_d = np.linalg.norm(points[i] - points[j], axis=1)
    proj_d = np.linalg.norm(ecef[i] - ecef[j], axis=1)
    assert np.abs(mesh_d / proj_d - 1.0).max() < 3e-5


def test_mesh_stays_within_the_error_bound_at_every_post(sf_usdz, sf_grid):
    out, report = sf_usdz
    _, points, tris, st, meta = _read(out)
    _, _, h = _enu_to_geodetic(meta["origin_lat_lon_h"], points)
    row, col = _posts(st, meta)
    # The mesh interpolated in grid space by matplotlib, at every post of the quad.
    interp = LinearTriInterpolator(Triangulation(col.astype(float), row.astype(float), tris), h)
    rr, cc = np.mgrid[0:sf_grid.shape[0], 0:sf_grid.shape[1]]
    z = np.ma.filled(interp(cc.ravel().astype(float), rr.ravel().astype(float)), np.nan)
    z = z.reshape(sf_grid.shape)
    dem = sf_grid.elevation.astype(np.float64)
    covered = np.isfinite(z)
    assert not (covered & np.isnan(dem)).any()  # voids are holes: no triangle over a void post
    err = np.abs(z - dem)[covered]
    assert err.max() <= BOUND_M + 0.01
    assert report.max_error_m <= BOUND_M
    assert err.max() == pytest.approx(report.max_error_m, abs=0.01)  # the report is the truth
    # Every valid post is on the mesh or reported dropped (next to a void).
    assert int((np.isfinite(dem) & ~covered).sum()) == report.dropped_posts
    assert report.vertices < 0.5 * np.isfinite(dem).sum()


def test_mesh_stays_within_the_bound_between_posts_too(sf_usdz, sf_grid):
    """A dense off-post sample against the DEM's bilinear surface (``ingest.reproject``'s GDAL-like
    kernel): within the bound plus the bilinear-vs-linear term of the cell, |h00 - h10 - h01 +
    h11| / 4, which even the full-resolution triangulation of the posts carries."""
    out, report = sf_usdz
    _, points, tris, st, meta = _read(out)
    _, _, h = _enu_to_geodetic(meta["origin_lat_lon_h"], points)
    row, col = _posts(st, meta)
    interp = LinearTriInterpolator(Triangulation(col.astype(float), row.astype(float), tris), h)
    rng = np.random.default_rng(1)
    n = 200_000
    r = rng.uniform(0, sf_grid.shape[0] - 1, n)
    c = rng.uniform(0, sf_grid.shape[1] - 1, n)
    z = np.ma.filled(interp(c, r), np.nan)
    dem = sf_grid.elevation.astype(np.float64)
    r0, c0 = np.floor(r).astype(int), np.floor(c).astype(int)
    h00, h01, h10, h11 = dem[r0, c0], dem[r0, c0 + 1], dem[r0 + 1, c0], dem[r0 + 1, c0 + 1]
    full_cell = np.isfinite(h00 + h01 + h10 + h11) & np.isfinite(z)
    twist = np.abs(h00 - h01 - h10 + h11) / 4.0
    gt = sf_grid.geotransform
    x = gt[0] + (c + 0.5) * gt[1]
    y = gt[3] + (r + 0.5) * gt[5]
    b = np.asarray(sample_bilinear(sf_grid, x, y), dtype=np.float64)
    assert full_cell.sum() > 0.9 * n
    err = np.abs(z - b)[full_cell]
    assert (err <= BOUND_M + twist[full_cell] + 0.01).all()
    assert err.max() > 0  # the sample does probe between posts


def test_usd_validation_reports_no_errors(sf_usdz, tmp_path):
    out, _ = sf_usdz
    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    assert len(validators) >= 20
    context = UsdValidation.ValidationContext(validators)
    errors = context.Validate(Usd.Stage.Open(str(out)))
    assert [e.GetErrorAsString() for e in errors] == []
    # The validators do look: a stage without the metadata fails the same run.
    bare = tmp_path / "bare.usda"
    stage = Usd.Stage.CreateNew(str(bare))
    UsdGeom.Mesh.Define(stage, "/M")
    stage.GetRootLayer().Save()
    assert len(context.Validate(Usd.Stage.Open(str(bare)))) > 0


def test_package_follows_the_arkit_rules(sf_usdz):
    """The rules of usd-core's ARKit compliance checker (not shipped in the wheel), checked here:
    a single usdc root layer first in the package, png textures inside it, only the prim types
    and shaders Quick Look renders, shaders inside materials, extents on every mesh."""
    out, _ = sf_usdz
    with zipfile.ZipFile(out) as z:
        infos = z.infolist()
    assert infos[0].filename.endswith(".usdc")
    assert [i.filename for i in infos if i.filename.endswith((".usd", ".usda", ".usdc"))] == [infos[0].filename]
    assert all(i.compress_type == zipfile.ZIP_STORED for i in infos)  # usdz: stored, not deflated
    assert all(i.filename.endswith((".usdc", ".png", ".jpg")) for i in infos)
    stage = Usd.Stage.Open(str(out))
    assert len(stage.GetUsedLayers()) <= 2  # the root layer (and the session layer)
    allowed_types = {"Xform", "Scope", "Mesh", "Material", "Shader", "GeomSubset"}
    allowed_shaders = {"UsdPreviewSurface", "UsdUVTexture", "UsdPrimvarReader_float2", "UsdTransform2d"}
    for prim in stage.Traverse():
        assert prim.GetTypeName() in allowed_types, prim.GetPath()
        if prim.IsA(UsdShade.Shader):
            assert UsdShade.Shader(prim).GetIdAttr().Get() in allowed_shaders
            assert any(p.IsA(UsdShade.Material) for p in [prim.GetParent()]), prim.GetPath()
        if prim.IsA(UsdGeom.Mesh):
            assert UsdGeom.Mesh(prim).GetExtentAttr().HasAuthoredValue()


def test_usda_and_usdc_by_suffix_with_the_texture_beside(sf_grid, tmp_path):
    for suffix, magic in ((".usda", b"#usda"), (".usdc", b"PXR-USDC")):
        out = tmp_path / f"t{suffix}"
        report = export_usd(sf_grid, out, max_vertices=5_000)
        assert out.read_bytes()[:len(magic)] == magic
        assert (tmp_path / report.texture).is_file()
        stage, points, _, _, _ = _read(out)
        assert len(points) == report.vertices <= 5_000
        assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
        tex = [UsdShade.Shader(p) for p in stage.Traverse() if p.GetName() == "ColourTexture"][0]
        assert tex.GetInput("file").Get().resolvedPath.endswith(report.texture)


def test_exaggeration_scales_heights_not_ground_distances(sf_grid, tmp_path):
    a = export_usd(sf_grid, tmp_path / "a.usdc", max_error=5.0)
    b = export_usd(sf_grid, tmp_path / "b.usdc", max_error=5.0, exaggeration=3.0)
    _, pa, ta, sa, ma = _read(a.path)
    _, pb, tb, sb, mb = _read(b.path)
    assert np.array_equal(ta, tb) and np.allclose(sa, sb)  # decimation in DEM metres: same mesh
    # Each vertex moves by the extra height along its own ellipsoid normal (which tilts away
    # from the frame's up with distance from the centre: ~0.6 m sideways for 680 m at 7 km).
    # The height is the vertex's own (the DEM's, or a clip point's plane on the far edges).
    lon, lat, dem = _enu_to_geodetic(ma["origin_lat_lon_h"], pa)
    dem = np.asarray(dem, np.float64)
    phi, lam = np.radians(lat), np.radians(lon)
    normal_ecef = np.stack([np.cos(phi) * np.cos(lam), np.cos(phi) * np.sin(lam), np.sin(phi)], axis=1)
    lat0, lon0, _ = ma["origin_lat_lon_h"]
    p0, l0 = np.radians(lat0), np.radians(lon0)
    basis = np.array([[-np.sin(l0), np.cos(l0), 0.0],
                      [-np.sin(p0) * np.cos(l0), -np.sin(p0) * np.sin(l0), np.cos(p0)],
                      [np.cos(p0) * np.cos(l0), np.cos(p0) * np.sin(l0), np.sin(p0)]])
    normal_enu = normal_ecef @ basis.T
    np.testing.assert_allclose(pb - pa, 2.0 * dem[:, None] * normal_enu, atol=0.02)
    assert b.max_error_m == a.max_error_m


def test_voids_become_holes_never_spikes(tmp_path):
    rows, cols = 80, 100
    yy, xx = np.mgrid[0:rows, 0:cols]
    h = (1500.0 + 60.0 * np.sin(xx / 11.0) + 0.3 * yy).astype(np.float32)
    void = (xx - 50) ** 2 + (yy - 40) ** 2 < 15 ** 2
    h[void] = np.nan
    grid = Grid(elevation=h, geotransform=(1000.0, 10.0, 0.0, 5000.0, 0.0, -10.0),
                crs=SourceCRS(system="local"), pixel_is_point=False, source="synthetic")
    report = export_usd(grid, tmp_path / "hole.usda", max_error=1.0)
    assert report.origin is None
    _, points, tris, st, meta = _read(report.path)
    assert points[:, 2].min() > 1400.0  # no vertex pulled to zero (or to any fill value)
    row, col = _posts(st, meta)
    assert not void[row, col].any()
    # Local metres: a vertex sits at its post's ground position about the grid's centre.
    np.testing.assert_allclose(points[:, 0], (col + 0.5) * 10.0 - cols * 5.0, atol=1e-3)
    np.testing.assert_allclose(points[:, 1], -(row + 0.5) * 10.0 + rows * 5.0, atol=1e-3)
    # The void is a hole: no triangle covers any void post, every other post is covered.
    finder = Triangulation(col.astype(float), row.astype(float), tris).get_trifinder()
    inside = finder(xx.ravel().astype(float), yy.ravel().astype(float)).reshape(h.shape)
    assert (inside[void] == -1).all()
    assert (inside[~void] >= 0).sum() + report.dropped_posts == (~void).sum()


def test_triangles_face_up_for_north_up_and_south_up_grids(sf_usdz, tmp_path):
    def cross_z(points, tris):
        a, b, c = points[tris[:, 0]], points[tris[:, 1]], points[tris[:, 2]]
        return (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])

    _, points, tris, _, _ = _read(sf_usdz[0])
    assert (cross_z(points, tris) > 0).all()  # right-handed, counter-clockwise from +z
    yy, xx = np.mgrid[0:30, 0:40]
    h = (100.0 + 5.0 * np.sin(xx / 4.0) + yy).astype(np.float32)
    for i, gt in enumerate(((0.0, 10.0, 0.0, 0.0, 0.0, -10.0), (0.0, 10.0, 0.0, 0.0, 0.0, 10.0))):
        grid = Grid(elevation=h, geotransform=gt, crs=SourceCRS(system="local"))
        # A new name each time: USD's layer registry would hand back the layer already open.
        report = export_usd(grid, tmp_path / f"g{i}.usda", max_error=0.5)
        stage, points, tris, _, _ = _read(report.path)
        assert (cross_z(points, tris) > 0).all(), gt
        normals = np.array(_mesh(stage).GetNormalsAttr().Get())
        assert (normals[:, 2] > 0.5).all()
        # South-up: row 0 is the southern row, so heights rise to the north instead.
        north = points[:, 1] > 0
        rising = points[north, 2].mean() > points[~north, 2].mean()
        assert rising == (gt[5] > 0)


def test_bad_requests_raise_one_line_errors(sf_grid, tmp_path, monkeypatch):
    with pytest.raises(IngestError, match=r"'\.obj'"):
        export_usd(sf_grid, tmp_path / "x.obj")
    with pytest.raises(IngestError, match="exaggeration"):
        export_usd(sf_grid, tmp_path / "x.usdz", exaggeration=0.0)
    empty = Grid(elevation=np.full((4, 4), np.nan, np.float32), geotransform=(0, 1, 0, 0, 0, -1),
                 crs=SourceCRS(system="local"))
    with pytest.raises(IngestError, match="void"):
        export_usd(empty, tmp_path / "x.usdz")
    # A single profile has no area: refused in one line naming its shape (the server's job error).
    profile = Grid(elevation=np.arange(1201, dtype=np.float32).reshape(1201, 1),
                   geotransform=(0, 1, 0, 0, 0, -1), crs=SourceCRS(system="local"))
    with pytest.raises(IngestError, match="1201 x 1") as exc:
        export_usd(profile, tmp_path / "x.usdz")
    assert "\n" not in str(exc.value)
    # Over the decimation grid's size limit: refused before any work, naming the shape.
    monkeypatch.setattr(usd, "MAX_PADDED_POSTS", 10_000)
    big = Grid(elevation=np.zeros((300, 200), np.float32), geotransform=(0, 1, 0, 0, 0, -1),
               crs=SourceCRS(system="local"))
    with pytest.raises(IngestError, match="300 x 200"):
        export_usd(big, tmp_path / "x.usdz")
    with pytest.raises(IngestError, match="no-such"):
        export_usd(tmp_path / "no-such.dem", tmp_path / "x.usdz")
