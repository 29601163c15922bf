"""The include convention, implemented in Python and in TypeScript, gives identical source."""
from __future__ import annotations

import os
import shutil
import subprocess

from tests.helpers import require
from tests.render.render_cases import REPO
from server.headless import programs


def test_python_and_typescript_expand_every_shader_identically(tmp_path):
    vitest = REPO / "node_modules" / ".bin" / "vitest"
    require(shutil.which("node") is not None and vitest.exists(), "node and node_modules/.bin/vitest (npm ci)")
    out = tmp_path / "ts"
    env = dict(os.environ, HEIGHTCAST_SHADER_DUMP=str(out))
    proc = subprocess.run([str(vitest), "run", "tests/web/shader_source.test.ts"], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    names = sorted(p.name for p in programs.SHADER_DIR.glob("*.glsl"))
    assert len(names) >= 5
    for name in names:
        ts = (out / name).read_text(encoding="utf-8")
        assert ts == programs.expand_source(name), f"{name}: TS and Python expansions differ"
        if not name.startswith("_"):
            ts_def = (out / (name + ".defines")).read_text(encoding="utf-8")
            assert ts_def == programs.expand_source(name, defines={"HEIGHTCAST_A": "1", "B": "x y"}), name
