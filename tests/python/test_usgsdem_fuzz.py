"""Property-based fuzzing of the USGS DEM reader on mutated real files: only DemFormatError comes out.

Mutations: truncation, byte flips, random byte runs written over the file, splices of one real
file into another, insertions and deletions. Each example either reads (a grid of the declared
shape) or raises ``DemFormatError`` with a byte offset inside (or just past) the file.
"""
from __future__ import annotations

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ingest import usgsdem
from ingest.usgsdem import DemFormatError

FILES = ["San_Fran_North.dem", "San_Fran_North_unblocked.dem", "022gdeme_truncated", "39079G6_truncated.dem",
         "4619old_truncated.dem", "record_1025_crlf.dem", "114p01_0100_deme_truncated.dem",
         "usgsdem_with_spaces_after_byte_864.dem"]
# a small limit keeps a mutated header from asking for a gigabyte in the test
LIMIT = 4_000_000

_cache: dict[str, bytes] = {}


def _data(usgsdem_dir, name: str) -> bytes:
    if name not in _cache:
        _cache[name] = (usgsdem_dir / name).read_bytes()
    return _cache[name]


def _check(data: bytes) -> None:
    try:
        dem = usgsdem.parse(data, max_posts=LIMIT)
    except DemFormatError as e:
        assert 0 <= e.offset <= len(data) + 1024, e
        assert f"byte {e.offset}" in str(e) and e.field
        return
    rows, cols = dem.elevation.shape
    assert dem.elevation.dtype == np.float32 and cols == dem.header.profile_count and rows >= 1


SETTINGS = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
                derandomize=True)


@settings(max_examples=50, **SETTINGS)
@given(name=st.sampled_from(FILES), frac=st.floats(0.0, 1.0))
def test_truncation(usgsdem_dir, name, frac):
    data = _data(usgsdem_dir, name)
    _check(data[: int(len(data) * frac)])


@settings(max_examples=60, **SETTINGS)
@given(name=st.sampled_from(FILES),
       flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), min_size=1, max_size=8),
       head=st.booleans())
def test_byte_flips(usgsdem_dir, name, flips, head):
    data = bytearray(_data(usgsdem_dir, name))
    span = min(len(data), 1200) if head else len(data)  # half the examples hit the A record and first B header
    for where, value in flips:
        data[min(span - 1, int(where * span))] = value
    _check(bytes(data))


@settings(max_examples=50, **SETTINGS)
@given(a=st.sampled_from(FILES), b=st.sampled_from(FILES), fa=st.floats(0, 1), fb=st.floats(0, 1),
       n=st.integers(1, 3000))
def test_splices(usgsdem_dir, a, b, fa, fb, n):
    da, db = _data(usgsdem_dir, a), _data(usgsdem_dir, b)
    i, j = int(fa * len(da)), int(fb * len(db))
    _check(da[:i] + db[j : j + n] + da[i + n :])


@settings(max_examples=40, **SETTINGS)
@given(name=st.sampled_from(FILES), where=st.floats(0, 1), junk=st.binary(min_size=1, max_size=64),
       delete=st.integers(0, 64))
def test_insertions_and_deletions(usgsdem_dir, name, where, junk, delete):
    data = _data(usgsdem_dir, name)
    i = int(where * len(data))
    _check(data[:i] + junk + data[i + delete :])
