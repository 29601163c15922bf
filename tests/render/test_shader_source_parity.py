"""The include convention, implemented in Python and in TypeScript, gives identical source."""
from __future__ import annotations


from tests.helpers import run_vitest
from server.headless import programs


def test_python_and_typescript_expand_every_shader_identically(tmp_path):
    out = tmp_path / "ts"
    run_vitest("tests/web/shader_source.test.ts", {"HEIGHTCAST_SHADER_DUMP": str(out)}, timeout=120)
    names = sorted(p.name for p in programs.SHADER_DIR.glob("*.glsl"))
    assert len(names) >= 5
    for name in names:
        ts = (out / name).read_text(encoding="utf-8")
        assert ts == programs.expand_source(name), f"{name}: TS and Python expansions differ"
        if not name.startswith("_"):
            ts_def = (out / (name + ".defines")).read_text(encoding="utf-8")
            assert ts_def == programs.expand_source(name, defines={"HEIGHTCAST_A": "1", "B": "x y"}), name
