"""Screenshot tests: fixed views against golden PNGs with OpenImageIO's ImageBufAlgo.compare.

Threshold: a pixel fails when any channel differs by more than 0.1 (about 26/255); a view passes when
at most 1 % of its pixels fail and the mean absolute error is under 0.01. That absorbs float rounding
differences between GL drivers along silhouettes, and nothing larger. Goldens change only through
`make goldens` (tests/render/regenerate_goldens.py).
"""
from __future__ import annotations

import numpy as np
import OpenImageIO as oiio
import pytest

from tests.render import render_cases as rc
from server.headless import render as R
from server.headless.frame import write_png

FAIL_THRESH = 0.1
MAX_FAIL_SHARE = 0.01
MAX_MEAN_ERROR = 0.01
VIEWS = rc.golden_views()


@pytest.mark.gl
@pytest.mark.parametrize("name", sorted(VIEWS))
def test_view_matches_golden(name, tmp_path):
    rc.gl_context_or_skip()
    golden = rc.GOLDEN_DIR / f"{name}.png"
    assert golden.is_file(), f"missing golden {golden}: run `make goldens` and review the images"
    h, colour, cam, kw = VIEWS[name]
    result = R.render(h, colour, cam, size=rc.GOLDEN_SIZE, **kw)
    out = tmp_path / f"{name}.png"
    write_png(result.image, out)
    a, b = oiio.ImageBuf(str(out)), oiio.ImageBuf(str(golden))
    assert (a.spec().width, a.spec().height) == (b.spec().width, b.spec().height)
    cmp = oiio.ImageBufAlgo.compare(a, b, FAIL_THRESH, FAIL_THRESH / 2)
    pixels = a.spec().width * a.spec().height
    assert cmp.nfail <= MAX_FAIL_SHARE * pixels and cmp.meanerror <= MAX_MEAN_ERROR, (
        f"{name}: {cmp.nfail} pixels over {FAIL_THRESH}, mean error {cmp.meanerror:.4f}, max {cmp.maxerror:.3f} "
        f"at {cmp.maxx},{cmp.maxy} (rendered: {out})")


def test_compare_catches_a_changed_image(tmp_path):
    """The comparison itself can fail: a golden against a visibly changed copy of itself."""
    golden = rc.GOLDEN_DIR / "hills_sun_water_maxmip_bilinear.png"
    assert golden.is_file()
    buf = oiio.ImageBuf(str(golden))
    px = buf.get_pixels(oiio.UINT8).copy()
    px[: px.shape[0] // 4] = 255 - px[: px.shape[0] // 4]
    changed = tmp_path / "changed.png"
    write_png(np.ascontiguousarray(px), changed)
    cmp = oiio.ImageBufAlgo.compare(oiio.ImageBuf(str(changed)), buf, FAIL_THRESH, FAIL_THRESH / 2)
    assert cmp.nfail > MAX_FAIL_SHARE * buf.spec().width * buf.spec().height
