"""USGS DEM reader against GDAL 3.6.2's reading of every real file in ../shared/data/usgsdem.

The reference is GDAL's (``reference/NAME.json`` + ``.npy``, in the file's own elevation units);
where we read a different datum than GDAL, the test says which bytes we read and why.
"""
from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from tests.helpers import require
from ingest import _usgsdem_fields as F, usgsdem
from ingest._usgsdem_fields import float_field, int_field, native_fill
from ingest.errors import IngestError
from ingest.grid import Grid
from ingest.usgsdem import DemFormatError

READABLE = [
    "022gdeme_truncated",
    "114p01_0100_deme_truncated.dem",
    "39079G6_truncated.dem",
    "4619old_truncated.dem",
    "San_Fran_North.dem",
    "San_Fran_North_unblocked.dem",
    "jacksboro_geo.dem",
    "record_1025_ending_with_linefeed.dem",
    "record_1025_crlf.dem",
    "usgsdem_with_spaces_after_byte_864.dem",
]

GDAL_DATUMS = {
    "North_American_Datum_1927": "NAD27",
    "North_American_Datum_1983": "NAD83",
    "World_Geodetic_System_1972": "WGS72",
    "WGS_1984": "WGS84",
}

# Files where we are convinced GDAL's datum is wrong: name -> (our datum, why).
DATUM_DISAGREEMENTS = {
    # SDTS2DEM v0.013 wrote the A-record tail one byte late: bytes 888/890/892 hold "0 2 1"
    # (suspect flag 0, vertical datum 2 = NGVD29, horizontal datum 1 = NAD27 in columns
    # 887..888 / 889..890 / 891..892). GDAL reads the two bytes at 890 ("2 ") and says WGS72.
    # The same writer's San Francisco North (v0.018, standard columns) has " 2" " 1": NGVD29 and
    # NAD27, what 7.5-minute quads of the 1990s were cast on.
    "39079G6_truncated.dem": ("NAD27", 891),
    # CDED writes the datum pair "1 4" three bytes early (ending at 886 and 888, after a
    # profile count written as I3): vertical 1 (mean sea level), horizontal 4 = NAD83, the datum
    # CDED is distributed in. GDAL finds blanks at 890..891 and falls back to NAD27.
    "022gdeme_truncated": ("NAD83", 887),
    "114p01_0100_deme_truncated.dem": ("NAD83", 887),
}

EPSG_GEOGRAPHIC = {"NAD27": 4267, "NAD83": 4269, "WGS84": 4326, "WGS72": 4322}
EPSG_UTM = {"NAD27": 26700, "NAD83": 26900, "WGS84": 32600, "WGS72": 32200}


def reference(usgsdem_dir: Path, name: str) -> tuple[dict, np.ndarray]:
    ref = json.loads((usgsdem_dir / "reference" / f"{name}.json").read_text())
    return ref, np.load(usgsdem_dir / "reference" / f"{name}.npy")


def expected_values(usgsdem_dir: Path, name: str) -> tuple[dict, np.ndarray]:
    """GDAL's reading; for the CRLF file (GDAL 3.6 fails on it) that of the LF original."""
    ref, arr = reference(usgsdem_dir, name)
    if name == "record_1025_crlf.dem":
        assert "record_1025_ending_with_linefeed.dem" in ref["note"]
        ref, arr = reference(usgsdem_dir, "record_1025_ending_with_linefeed.dem")
    return ref, arr


@pytest.mark.parametrize("name", READABLE)
def test_reads_every_real_file_like_gdal(usgsdem_dir, name):
    ref, arr = expected_values(usgsdem_dir, name)
    dem = usgsdem.read(usgsdem_dir / name)
    assert dem.elevation.dtype == np.float32
    assert dem.elevation.shape == (ref["rows"], ref["cols"])
    assert dem.geotransform == tuple(ref["geotransform"])
    # NaN exactly where GDAL has nodata, every other value equal after unit conversion
    np.testing.assert_array_equal(np.isnan(dem.elevation), np.isnan(arr))
    to_m = 0.3048 if ref["units"] == "ft" else 1.0
    valid = ~np.isnan(arr)
    np.testing.assert_array_equal(dem.elevation[valid], (arr[valid].astype(np.float64) * to_m).astype(np.float32))
    assert int(np.isnan(dem.elevation).sum()) == ref["voids"]


@pytest.mark.parametrize("name", READABLE)
def test_crs_matches_gdal_or_the_documented_disagreement(usgsdem_dir, name):
    ref, _ = expected_values(usgsdem_dir, name)
    dem = usgsdem.read(usgsdem_dir / name)
    gdal_datum = GDAL_DATUMS[ref["datum"]]
    if name in DATUM_DISAGREEMENTS:
        ours, offset = DATUM_DISAGREEMENTS[name]
        assert gdal_datum != ours  # the disagreement is real: GDAL's reading is what the note says
        assert dem.source_crs.datum == ours
        assert dem.header.horizontal_datum_offset == offset
    else:
        assert dem.source_crs.datum == gdal_datum
    datum = dem.source_crs.datum
    if ref["utm_zone"]:
        assert dem.source_crs.system == "utm" and dem.source_crs.zone == ref["utm_zone"]
        assert dem.source_crs.units == "metre"
        assert dem.crs == EPSG_UTM[datum] + ref["utm_zone"]
    else:
        assert dem.source_crs.system == "geographic"
        # GDAL reports geographic USGS DEMs in degrees; so does our geotransform
        assert ref["wkt"].startswith("GEOGCS") and 'UNIT["degree"' in ref["wkt"]
        assert dem.source_crs.units == "degree"
        assert dem.crs == EPSG_GEOGRAPHIC[datum]


def test_epsg_codes_of_the_named_quads(usgsdem_dir):
    assert usgsdem.read(usgsdem_dir / "San_Fran_North.dem").crs == 26710  # NAD27 / UTM 10N
    assert usgsdem.read(usgsdem_dir / "jacksboro_geo.dem").crs == 4267  # NAD27 geographic
    assert usgsdem.read(usgsdem_dir / "39079G6_truncated.dem").crs == 26717


def test_crlf_file_matches_its_lf_original(usgsdem_dir):
    lf = usgsdem.read(usgsdem_dir / "record_1025_ending_with_linefeed.dem")
    crlf = usgsdem.read(usgsdem_dir / "record_1025_crlf.dem")
    np.testing.assert_array_equal(lf.elevation, crlf.elevation)
    assert lf.geotransform == crlf.geotransform and lf.crs == crlf.crs


def test_unblocked_quad_equals_the_blocked_one(usgsdem_dir):
    a = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    b = usgsdem.read(usgsdem_dir / "San_Fran_North_unblocked.dem")
    assert a.header.layout == "blocked" and b.header.layout == "lines"
    np.testing.assert_array_equal(a.elevation, b.elevation)


def test_quad_has_a_void_collar_from_staggered_profiles(usgsdem_dir):
    dem = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    posts = dem.profiles["posts"]
    assert len(set(posts.tolist())) > 1  # staggered starts and lengths
    # every column has void at top or bottom outside its profile
    assert np.isnan(dem.elevation[0]).any() and np.isnan(dem.elevation[-1]).any()


def test_truncated_fema_header_raises_a_clear_error(usgsdem_dir):
    ref = json.loads((usgsdem_dir / "reference" / "fema06-140cm_2995441b_truncated.dem.json").read_text())
    assert "read_error" in ref  # GDAL raises too
    with pytest.raises(DemFormatError) as e:
        usgsdem.read(usgsdem_dir / "fema06-140cm_2995441b_truncated.dem")
    assert e.value.offset == 1024  # the file's end
    assert "file ends" in str(e.value) and "profile 1" in str(e.value)


def test_fema_header_fields_of_the_latest_a_record(usgsdem_dir):
    h = usgsdem.read_header(usgsdem_dir / "fema06-140cm_2995441b_truncated.dem")  # the A record alone
    assert (h.source_date, h.revision_date, h.inspection_flag) == (2006, 2006, "I")
    assert (h.vertical_datum, h.horizontal_datum, h.data_edition, h.percent_void) == (3, 4, 1, 9)
    assert (h.planimetric_system, h.zone, h.profile_count) == (1, 15, 2129)
    assert h.resolution == (1.4, 1.4, 0.001844)
    assert h.layout == "lines" and h.data_start == 918


def test_old_format_a_record_assumes_nad27_and_keeps_fill_values(usgsdem_dir):
    dem = usgsdem.read(usgsdem_dir / "4619old_truncated.dem")
    assert dem.header.old_format and dem.header.horizontal_datum is None
    assert dem.source_crs.datum == "NAD27"
    assert np.nanmin(dem.elevation) == -32000.0  # a fill value that is data, not void


def test_header_fields_and_header_dict_are_json(usgsdem_dir):
    dem = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    assert dem.name.startswith("SAN FRANCISCO NORTH")
    assert (dem.planimetric_system, dem.zone, dem.ground_units, dem.elevation_units) == (1, 10, 2, 2)
    assert dem.resolution == (30.0, 30.0, 1.0) and dem.profile_count == 370
    assert len(dem.projection_params) == 15 and len(dem.corners) == 4
    assert (dem.vertical_datum, dem.horizontal_datum) == (2, 1)
    d = usgsdem.header_dict(dem)
    back = json.loads(json.dumps(d))
    assert back["epsg"] == 26710 and back["rows"] == 466 and back["cols"] == 370
    assert back["horizontal_datum_name"] == "NAD27" and back["vertical_datum_name"] == "NGVD29"


def test_to_grid_keeps_gdal_geotransform_and_units(usgsdem_dir):
    dem = usgsdem.read(usgsdem_dir / "jacksboro_geo.dem")
    g = dem.to_grid()
    assert isinstance(g, Grid)
    assert g.geotransform == dem.geotransform and g.pixel_is_point
    assert g.crs.system == "geographic" and g.crs.units == "degree" and g.crs.epsg == 4267
    assert g.header["ground_units_name"] == "arcsecond"  # the file's own units, stated
    assert g.elevation is dem.elevation


@pytest.mark.parametrize("name", ["San_Fran_North.dem", "114p01_0100_deme_truncated.dem", "39079G6_truncated.dem"])
def test_cpp_kernel_equals_numpy_path(usgsdem_dir, name):
    require(native_fill is not None, "the C++ USGS DEM kernel (ingest._geo) is not built")
    a = usgsdem.read(usgsdem_dir / name, native=True)
    b = usgsdem.read(usgsdem_dir / name, native=False)
    np.testing.assert_array_equal(a.elevation, b.elevation)


def test_cpp_kernel_is_built():
    require(native_fill is not None, "ingest._geo.usgsdem_fill missing: rebuild the extension (pip install -e .)")


# ---------------------------------------------------------------------------------- synthetic variants


def _sf(usgsdem_dir) -> bytearray:
    return bytearray((usgsdem_dir / "San_Fran_North.dem").read_bytes())


def test_feet_are_converted_to_metres(usgsdem_dir):
    data = _sf(usgsdem_dir)
    data[534:540] = b"     1"  # elevation units: feet
    dem = usgsdem.parse(bytes(data))
    ref = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    np.testing.assert_allclose(dem.elevation, ref.elevation * np.float32(0.3048), rtol=1e-6)


def test_junk_after_a_profile_is_ignored(usgsdem_dir):
    data = _sf(usgsdem_dir)
    # profile 1 has 96 posts: slots 24+96.. of its block are blank; write junk there (GDAL skips
    # to the next 1024 boundary, so do we)
    start = 1024 + 144 + 96 * 6
    data[start : start + 24] = b"  9999  9999-32767   123"
    dem = usgsdem.parse(bytes(data))
    np.testing.assert_array_equal(dem.elevation, usgsdem.read(usgsdem_dir / "San_Fran_North.dem").elevation)


def test_junk_block_between_profiles_is_skipped(usgsdem_dir):
    data = _sf(usgsdem_dir)
    dem0 = usgsdem.read(usgsdem_dir / "San_Fran_North.dem")
    k = int(dem0.profiles["first_block"][1])
    cut = 1024 + 1024 * k
    junk = (b"   777" * 170).ljust(1024)
    dem = usgsdem.parse(bytes(data[:cut] + junk + data[cut:]))
    np.testing.assert_array_equal(dem.elevation, dem0.elevation)


def test_type_c_record_is_read(usgsdem_dir):
    data = (usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem").read_bytes()
    c = b"".join(b"%6d" % v for v in (1, 0, 0, 1, 30, 1, 2, 3, 4, 25)).ljust(1024)
    dem = usgsdem.parse(data + c)
    assert dem.accuracy == {"datum_stats_available": 1, "datum_rmse_x": 0, "datum_rmse_y": 0,
                            "datum_rmse_z": 1, "datum_sample_size": 30, "dem_stats_available": 1,
                            "dem_rmse_x": 2, "dem_rmse_y": 3, "dem_rmse_z": 4, "dem_sample_size": 25}
    assert usgsdem.read(usgsdem_dir / "usgsdem_with_spaces_after_byte_864.dem").accuracy is None


def test_dd_unblocked_copy_reads_like_gdal_reads_the_original(usgsdem_dir, tmp_path):
    require(shutil.which("dd") is not None, "dd")
    out = tmp_path / "jb_unblocked.dem"
    subprocess.run(["dd", f"if={usgsdem_dir / 'jacksboro_geo.dem'}", f"of={out}", "ibs=4096", "cbs=1024",
                    "conv=unblock", "status=none"], check=True)
    ref, arr = reference(usgsdem_dir, "jacksboro_geo.dem")
    dem = usgsdem.read(out)
    assert dem.header.layout == "lines" and dem.geotransform == tuple(ref["geotransform"])
    np.testing.assert_array_equal(dem.elevation, arr)


# ---------------------------------------------------------------------------------- bad input


def test_wrong_magic_names_offset_and_field(usgsdem_dir):
    data = _sf(usgsdem_dir)
    data[150:156] = b"  junk"
    with pytest.raises(DemFormatError) as e:
        usgsdem.parse(bytes(data))
    assert e.value.offset == 150 and "pattern" in e.value.field and "byte 150" in str(e.value)


def test_absurd_size_is_refused_before_allocation(usgsdem_dir):
    data = _sf(usgsdem_dir)
    data[858:864] = b"999999"  # 466 rows x 999999 profiles ~ 4.7e8 posts > default limit
    with pytest.raises(DemFormatError) as e:
        usgsdem.parse(bytes(data))
    assert e.value.offset == 858 and "exceeds the limit" in str(e.value)
    # a header claiming 10^9 posts by its corners (rows) is refused as well
    data = _sf(usgsdem_dir)
    data[618:642] = b"  1.000000000000000D+010"  # NW corner y: 1e10 m -> 3e8 rows
    with pytest.raises(DemFormatError) as e:
        usgsdem.parse(bytes(data))
    assert e.value.field in ("corners", "profile count")


def test_max_posts_is_a_module_level_limit(usgsdem_dir, monkeypatch):
    monkeypatch.setattr(usgsdem, "max_posts", 1000)
    with pytest.raises(DemFormatError, match="exceeds the limit of 1000"):
        usgsdem.read(usgsdem_dir / "San_Fran_North.dem")


def test_non_numeric_elevation_names_its_byte(usgsdem_dir):
    data = _sf(usgsdem_dir)
    off = 1024 + 144 + 5 * 6  # profile 1, post 6
    data[off : off + 6] = b"  12x4"
    with pytest.raises(DemFormatError) as e:
        usgsdem.parse(bytes(data))
    assert e.value.offset == off and e.value.field == "profile 1 elevation 6" and e.value.value == b"  12x4"


def test_non_numeric_header_field(usgsdem_dir):
    data = _sf(usgsdem_dir)
    data[816:828] = b"3.0000X+001 "
    with pytest.raises(DemFormatError) as e:
        usgsdem.parse(bytes(data))
    assert e.value.offset == 816 and e.value.field == "x resolution"


@pytest.mark.parametrize("cut", [10, 900, 1100, 5000, 600_000])
def test_truncated_files_raise_dem_format_error(usgsdem_dir, cut):
    data = (usgsdem_dir / "San_Fran_North.dem").read_bytes()[:cut]
    with pytest.raises(DemFormatError):
        usgsdem.parse(data)


def test_missing_file_is_an_ingest_error(tmp_path):
    with pytest.raises(IngestError):
        usgsdem.read(tmp_path / "nope.dem")


def test_field_rules_agree_between_numpy_and_cpp():
    """Every odd I6 field (signs, blanks, junk) parses the same in both kernels."""
    require(native_fill is not None, "the C++ USGS DEM kernel (ingest._geo) is not built")
    fields = [b"-32767", b"   -12", b"  12  ", b"+  123", b" ++12 ", b"1-2   ", b"      ", b"   -  ",
              b"  12x4", b"999999", b"-99999", b" 1 2 3", b"    +0", b"\x00\x00\x00\x00\x00\x00"]
    rng = np.random.default_rng(5)
    alphabet = np.frombuffer(b" 0123456789-+x", dtype=np.uint8)
    rand = alphabet[rng.integers(0, len(alphabet), (5000, 6))]
    six = np.concatenate([np.frombuffer(b"".join(fields), dtype=np.uint8).reshape(-1, 6), rand])
    # one profile per field: block k holds the field in its first post slot (byte 144)
    blocks = np.full((len(six), 1024), 32, dtype=np.uint8)
    blocks[:, 144:150] = six
    numpy_values = F.parse_fields_numpy(six)
    general = F.parse_slots_numpy(blocks)[:, F.HEADER_SLOTS]
    np.testing.assert_array_equal(numpy_values, general)
    for k in range(len(six)):  # the C++ kernel reports unparsable slots, places the rest
        out = np.full((1, 1), np.nan, dtype=np.float32)
        bad = native_fill(blocks, np.array([k]), np.array([1]), np.array([0]), np.zeros(1), 1.0, out)
        if general[k] <= F.BLANK:
            assert bad == k * F.SLOTS_PER_BLOCK + F.HEADER_SLOTS, six[k].tobytes()
        else:
            assert bad == -1
            expect = np.nan if general[k] == -32767 else np.float32(general[k])
            np.testing.assert_array_equal(out[0, 0], expect)


# ---------------------------------------------------------------------------------- live GDAL on variants

GDAL_READ = r"""
import json, sys
import numpy as np
from osgeo import gdal
gdal.UseExceptions()
ds = gdal.Open(sys.argv[1])
b = ds.GetRasterBand(1)
a = b.ReadAsArray().astype(np.float32)
a[a == -32767] = np.nan
np.save(sys.argv[2], a)
print(json.dumps({"gt": list(ds.GetGeoTransform()), "units": b.GetUnitType(), "wkt": ds.GetProjection(),
                  "type": gdal.GetDataTypeName(b.DataType)}))
"""


def gdal_read(path: Path, tmp: Path) -> tuple[dict, np.ndarray]:
    require(Path("/usr/bin/python3").exists() and shutil.which("gdalinfo") is not None, "python3-gdal")
    out = subprocess.run(["/usr/bin/python3", "-c", GDAL_READ, str(path), str(tmp / "g.npy")], check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout), np.load(tmp / "g.npy")


@pytest.mark.gdal
def test_feet_variant_equals_gdal_times_0_3048(usgsdem_dir, tmp_path):
    data = _sf(usgsdem_dir)
    data[534:540] = b"     1"  # elevation units: feet
    f = tmp_path / "ft.dem"
    f.write_bytes(bytes(data))
    ref, arr = gdal_read(f, tmp_path)
    assert ref["units"] == "ft" and ref["type"] == "Float32"  # GDAL keeps feet
    dem = usgsdem.read(f)
    assert dem.geotransform == tuple(ref["gt"])
    np.testing.assert_array_equal(np.isnan(dem.elevation), np.isnan(arr))
    np.testing.assert_allclose(dem.elevation, arr * 0.3048, rtol=1e-6)


@pytest.mark.gdal
def test_state_plane_variant_geometry_like_gdal(usgsdem_dir, tmp_path):
    data = _sf(usgsdem_dir)
    data[156:168] = b"     2   403"  # State Plane, zone 0403 (California III)
    f = tmp_path / "sp.dem"
    f.write_bytes(bytes(data))
    ref, arr = gdal_read(f, tmp_path)
    assert "California zone III" in ref["wkt"]
    dem = usgsdem.read(f)
    assert dem.source_crs.system == "stateplane" and dem.source_crs.zone == 403
    assert dem.source_crs.datum == "NAD27" and dem.source_crs.units == "metre"
    assert dem.geotransform == tuple(ref["gt"])
    np.testing.assert_array_equal(dem.elevation, arr)


@pytest.mark.gdal
def test_fractional_datum_elevation_is_kept_where_gdal_truncates_to_int16(usgsdem_dir, tmp_path):
    """GDAL stores metre DEMs with z resolution >= 1 as Int16 and truncates raw x res + offset;
    we keep the exact value (float32 metres). Truncating ours gives GDAL's."""
    data = _sf(usgsdem_dir)
    data[1024 + 72 : 1024 + 96] = b"  5.000000000000000D-001"  # profile 1 local datum elevation 0.5 m
    f = tmp_path / "frac.dem"
    f.write_bytes(bytes(data))
    ref, arr = gdal_read(f, tmp_path)
    assert ref["type"] == "Int16"
    dem = usgsdem.read(f)
    col = dem.elevation[:, 0]
    orig = usgsdem.read(usgsdem_dir / "San_Fran_North.dem").elevation[:, 0]
    np.testing.assert_array_equal(col[~np.isnan(col)], orig[~np.isnan(orig)] + np.float32(0.5))
    np.testing.assert_array_equal(np.trunc(dem.elevation), arr)


def test_fortran_fields():
    assert float_field(b"  0.5D+003") == 500.0
    assert float_field(b"3.00000e+001") == 30.0
    assert float_field(b" 1.5d-2 ") == 0.015
    assert float_field(b"  0.000000000000000D+000") == 0.0
    assert float_field(b"   -2.412000e+05") == -241200.0
    assert float_field(b"       ") is None and int_field(b"      ") is None
    assert int_field(b"   370") == 370 and int_field(b"  1   ") == 1 and int_field(b"-32767") == -32767
    for bad in (b"1.0 2.0", b"inf", b"nan", b"1_0", b"0x10", b"1.0E"):
        with pytest.raises(ValueError):
            float_field(bad)
    for bad in (b"  1x  ", b"1_000", b" 1.5  "):
        with pytest.raises(ValueError):
            int_field(bad)


@pytest.mark.gdal
def test_b_records_at_byte_864_after_an_old_a_record(usgsdem_dir, tmp_path):
    """A true old-format file: the A record's 864 bytes, then the profiles (GDAL's data start 864)."""
    data = (usgsdem_dir / "4619old_truncated.dem").read_bytes()
    assert not data[864:1024].strip()
    f = tmp_path / "old864.dem"
    f.write_bytes(data[:864] + data[1024:])
    ref, arr = gdal_read(f, tmp_path)
    dem = usgsdem.read(f)
    assert dem.header.data_start == 864 and dem.header.old_format
    assert dem.geotransform == tuple(ref["gt"])
    np.testing.assert_array_equal(dem.elevation, arr)
    _, orig = reference(usgsdem_dir, "4619old_truncated.dem")
    np.testing.assert_array_equal(dem.elevation, orig)
