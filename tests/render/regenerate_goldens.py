"""Regenerate the golden PNGs in tests/golden — the ONLY way they change.

    make goldens        (= .venv/bin/python -m tests.render.regenerate_goldens)

Renders every view of render_cases.golden_views() at GOLDEN_SIZE through the headless renderer and
overwrites tests/golden/NAME.png. Review the images (git diff shows them changed) before committing.
"""
from __future__ import annotations

import sys

from server.headless import render as R
from server.headless.frame import write_png
from tests.render import render_cases as rc


def main() -> int:
    rc.GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    for name, (h, colour, cam, kw) in rc.golden_views().items():
        result = R.render(h, colour, cam, size=rc.GOLDEN_SIZE, **kw)
        path = rc.GOLDEN_DIR / f"{name}.png"
        write_png(result.image, path)
        print(f"wrote {path} ({result.gl_renderer}, {result.seconds:.2f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
