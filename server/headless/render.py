"""Render one frame of a heightfield through EGL with the web/shaders programs, and read it back.

``render(heights_texels, colour, camera, mode=..., surface=..., size=...) -> RenderResult``.
Heights come north-up (row 0 = north, as readers and tile mosaics give them) in TEXELS (metres x
exaggeration / ground metres per texel), NaN for void; they are flipped on upload so that the
texture's row 0 is the southern row (heightfield y grows north). The dump arrays are what the
shader saw and did, per pixel, image row 0 = top.
"""
from __future__ import annotations

import io
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import egl  # noqa: F401  (sets PYOPENGL_PLATFORM before OpenGL is imported)
from .camera import Camera, parse_camera, pixel_rays, view_projection
from .programs import Program

MODES = {"classic": 0, "dda": 1, "maxmip": 2}
SURFACES = {"voxel": 0, "bilinear": 1}
SHADOWS = {"none": 0, "hard": 1, "translucent": 2, "penumbra": 3}
DEBUG = {"none": 0, "heat": 1, "exhausted": 2, "normals": 3}
VOID_HEIGHT = np.float32(-1.0e30)
SHADOW_OFFSET = 1.0e-3   # as in raycast.fragment.glsl


class RenderError(ValueError):
    """Bad render arguments; the message names the offending value."""


@dataclass(frozen=True)
class Scene:
    """Everything the shader is told besides the camera (texels, heightfield space)."""

    heights: np.ndarray          # float32 rows x cols, row 0 = SOUTH (texture order), NaN void
    surface: str
    mode: str
    wrap: bool
    cells: tuple[int, int]       # leaf cells (x, y)
    box_min: np.ndarray          # float64 (3,)
    box_max: np.ndarray
    levels: int                  # top mip level index of the height texture
    chain_size: tuple[int, int]  # its level-0 size (x, y), powers of two >= the samples
    max_steps: int
    classic_steps: int
    shadows: str = "none"
    light_kind: str = "sun"
    light: np.ndarray = field(default_factory=lambda: np.array([0.4, 0.3, 0.87]))
    ambient: float = 0.25
    translucency: float = 0.2
    penumbra_k: float = 8.0
    penumbra_min_t: float = 2.0
    water: bool = False
    water_level: float = 0.0
    water_colour: tuple[float, float, float] = (0.05, 0.18, 0.28)
    water_tint: float = 0.15


@dataclass
class RenderResult:
    """One rendered frame and its per-pixel dump (image row 0 = top; heightfield space)."""

    image: np.ndarray       # uint8 H x W x 4
    origin: np.ndarray      # float32 H x W x 3, ray origin (texels)
    direction: np.ndarray   # float32 H x W x 3, unit
    hit: np.ndarray         # bool H x W: the view ray met the terrain (water ignored)
    t: np.ndarray           # float32 H x W: ray parameter of the hit (texels along direction), NaN on a miss
    position: np.ndarray    # float32 H x W x 3: origin + t * direction as the shader computed it
    fetches: np.ndarray     # int32 H x W: texel fetches made by traverse() (view+shadow+reflection)
    exhausted: np.ndarray   # bool H x W: a traversal ran out of its iteration budget
    water: np.ndarray       # bool H x W: the view ray met the water plane before the terrain
    light: np.ndarray       # float32 H x W: light visibility at the hit (1 lit, 0 shadowed), 1e-3 steps
    drawn: np.ndarray       # bool H x W: the box covered the pixel (else origin/direction from numpy)
    scene: Scene
    gl_renderer: str
    seconds: float          # wall time of upload + max-mip build + draw + readback
    draw_seconds: float = float("nan")   # wall time of the raycast draw alone (glFinish before and after)
    heat_max: float = float("nan")       # fetch count the heat map shows as full heat (uHeatMax)

    @property
    def heights(self) -> np.ndarray:
        """The heights as the shader saw them: texels, row 0 = south (y = row), NaN void."""
        return self.scene.heights

    def dump(self) -> dict[str, np.ndarray]:
        """The --dump arrays (npz-ready)."""
        s = self.scene
        return {
            "origin": self.origin, "direction": self.direction, "hit": self.hit, "t": self.t,
            "position": self.position, "fetches": self.fetches, "exhausted": self.exhausted,
            "water": self.water, "light": self.light, "heights": s.heights,
            "surface": np.array(s.surface), "mode": np.array(s.mode), "wrap": np.array(s.wrap),
            "box_min": s.box_min, "box_max": s.box_max, "gl_renderer": np.array(self.gl_renderer),
            "heat_max": np.array(self.heat_max),
        }

    def save_dump(self, path: str | Path) -> None:
        np.savez_compressed(path, **self.dump())

    def png_bytes(self) -> bytes:
        return encode_png(self.image)


def encode_png(image: np.ndarray) -> bytes:
    """PNG bytes of an H x W x C uint8 image through OpenImageIO."""
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "f.png"
        write_png(image, p)
        return p.read_bytes()


def write_png(image: np.ndarray, path: str | Path) -> None:
    """Write an H x W x C uint8 image as PNG through OpenImageIO."""
    import OpenImageIO as oiio

    h, w, c = image.shape
    out = oiio.ImageOutput.create(str(path))
    if out is None:
        raise RenderError(f"OpenImageIO cannot write {path}: {oiio.geterror()}")
    out.open(str(path), oiio.ImageSpec(w, h, c, oiio.UINT8))
    out.write_image(np.ascontiguousarray(image))
    out.close()


# ---- scene ---------------------------------------------------------------------------------

def _pow2(n: int) -> int:
    return 1 << max(0, math.ceil(math.log2(max(n, 1))))


def make_scene(heights_texels: np.ndarray, camera: dict, *, mode: str, surface: str,
               wrap: bool = False, wrap_periods: float = 2.0, classic_steps: int | None = None,
               max_steps: int | None = None) -> Scene:
    """Validate arguments and compute the box, mip geometry and budgets (heights north-up)."""
    if mode not in MODES:
        raise RenderError(f"mode must be one of {sorted(MODES)}, got {mode!r}")
    if surface not in SURFACES:
        raise RenderError(f"surface must be one of {sorted(SURFACES)}, got {surface!r}")
    h = np.asarray(heights_texels, dtype=np.float32)
    if h.ndim != 2 or h.shape[0] < 1 or h.shape[1] < 1:
        raise RenderError(f"heights must be a 2-D array, got shape {h.shape}")
    tex = np.ascontiguousarray(h[::-1])          # row 0 = south
    rows, cols = tex.shape
    if wrap:
        if cols & (cols - 1) or rows & (rows - 1):
            raise RenderError(f"wrap needs power-of-two map sizes, got {cols} x {rows}")
        cells = (cols, rows)
    elif surface == "bilinear":
        cells = (max(cols - 1, 0), max(rows - 1, 0))
    else:
        cells = (cols, rows)
    valid = tex[np.isfinite(tex)]
    hmin, hmax = (float(valid.min()), float(valid.max())) if valid.size else (0.0, 1.0)

    light = camera.get("light") or {}
    water = camera.get("water") or None
    shadows = light.get("shadows", "none")
    if shadows not in SHADOWS:
        raise RenderError(f"light.shadows must be one of {sorted(SHADOWS)}, got {shadows!r}")
    kind = light.get("kind", "sun")
    if kind not in ("sun", "point"):
        raise RenderError(f"light.kind must be 'sun' or 'point', got {kind!r}")
    if kind == "sun":
        lv = np.asarray(light.get("direction", [0.4, 0.3, 0.87]), dtype=np.float64)
        if lv.shape != (3,) or not np.linalg.norm(lv) > 0:
            raise RenderError(f"light.direction must be 3 numbers, not all zero, got {light.get('direction')!r}")
        lv = lv / np.linalg.norm(lv)
    else:
        lv = np.asarray(light.get("position"), dtype=np.float64)
        if lv.shape != (3,):
            raise RenderError(f"light.position must be 3 numbers (texels), got {light.get('position')!r}")
    zlo, zhi = hmin, hmax
    wl = 0.0
    if water is not None:
        wl = float(water.get("level", 0.0))
        zlo, zhi = min(zlo, wl), max(zhi, wl)
    box_min = np.array([0.0, 0.0, zlo - 1.0])
    box_max = np.array([float(cells[0]), float(cells[1]), zhi + 0.01])
    if wrap:
        ext = wrap_periods * max(cols, rows)
        box_min[:2] = -ext
        box_max[:2] = np.array([cols, rows]) + ext
    chain = (_pow2(max(cols, cells[0], 1)), _pow2(max(rows, cells[1], 1)))   # level 0 holds the samples
    levels = int(math.log2(max(chain)))
    span = (box_max[:2] - box_min[:2])
    # Worst case of one traverse() over a span of sx x sy cells: every iteration advances past a
    # grid line (at most sx + sy + 2 of them), ascends at most once per level-(j+1) line crossed
    # (<= sx + sy + 2L in all) and descends at most L more times than it ascends:
    # <= 3 (sx + sy) + 5 L + 2. dda needs sx + sy + 2.
    max_steps = int(max_steps or 3 * (span[0] + span[1]) + 5 * levels + 8)
    return Scene(
        heights=tex, surface=surface, mode=mode, wrap=wrap, cells=cells, box_min=box_min,
        box_max=box_max, levels=levels, chain_size=chain, max_steps=max_steps,
        classic_steps=int(classic_steps or 1024), shadows=shadows, light_kind=kind, light=lv,
        ambient=float(light.get("ambient", 0.25)), translucency=float(light.get("translucency", 0.2)),
        penumbra_k=float(light.get("penumbra_k", 8.0)), penumbra_min_t=float(light.get("penumbra_min_t", 2.0)),
        water=water is not None, water_level=wl,
        water_colour=tuple(water.get("colour", (0.05, 0.18, 0.28))) if water else (0.05, 0.18, 0.28),
        water_tint=float(water.get("tint", 0.15)) if water else 0.15,
    )


# ---- GL ------------------------------------------------------------------------------------

def specialisation(scene: Scene, debug: str) -> dict[str, str]:
    """The #defines that fix raycast.fragment.glsl's mode, surface, wrap, shadows, water and debug
    view for ``scene`` at compile time (web/shaders/README.md, "Specialisation")."""
    return {"MODE": str(MODES[scene.mode]), "SURFACE": str(SURFACES[scene.surface]),
            "WRAP": "true" if scene.wrap else "false", "SHADOWS": str(SHADOWS[scene.shadows]),
            "WATER": "true" if scene.water else "false", "DEBUG_VIEW": str(DEBUG[debug])}


class _Renderer:
    """Programs and the empty vertex array, made once per process in the shared context."""

    def __init__(self) -> None:
        from OpenGL import GLES3 as gl

        from .programs import link_program

        self.ctx = egl.context()
        self.reduce = link_program("maxmip_reduce")
        self.vao = gl.glGenVertexArrays(1)
        self._raycast: dict[tuple[tuple[str, str], ...], Program] = {}

    def raycast(self, defines: dict[str, str] | None = None) -> Program:
        """The raycast program specialised by ``defines`` (none: the one program for everything,
        every setting a uniform), linked on first use and kept."""
        from .programs import link_program

        key = tuple(sorted((defines or {}).items()))
        if key not in self._raycast:
            self._raycast[key] = link_program("raycast", dict(key))
        return self._raycast[key]


_RENDERER: _Renderer | None = None


def renderer() -> _Renderer:
    global _RENDERER
    if _RENDERER is None:
        _RENDERER = _Renderer()
    return _RENDERER


def _texture(w: int, h: int, fmt: int, levels: int = 1) -> int:
    from OpenGL import GLES3 as gl

    tex = gl.glGenTextures(1)
    gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
    gl.glTexStorage2D(gl.GL_TEXTURE_2D, levels, fmt, w, h)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MIN_FILTER,
                       gl.GL_NEAREST_MIPMAP_NEAREST if levels > 1 else gl.GL_NEAREST)
    gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAG_FILTER, gl.GL_NEAREST)
    for p in (gl.GL_TEXTURE_WRAP_S, gl.GL_TEXTURE_WRAP_T):
        gl.glTexParameteri(gl.GL_TEXTURE_2D, p, gl.GL_CLAMP_TO_EDGE)
    return tex


def _check_fbo(label: str) -> None:
    from OpenGL import GLES3 as gl

    status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
    if status != gl.GL_FRAMEBUFFER_COMPLETE:
        raise RuntimeError(f"{label}: framebuffer incomplete (0x{int(status):x})")


def upload_heights(scene: Scene) -> int:
    """The height texture (unit 0): R32F with levels 0..scene.levels of scene.chain_size, level 0
    the samples (NaN -> VOID_HEIGHT; the power-of-two padding void too). build_maxmip() fills the
    levels above."""
    from OpenGL import GLES3 as gl

    rows, cols = scene.heights.shape
    px, py = scene.chain_size
    level0 = np.full((py, px), VOID_HEIGHT, np.float32)
    level0[:rows, :cols] = np.where(np.isfinite(scene.heights), scene.heights, VOID_HEIGHT)
    tex = _texture(px, py, gl.GL_R32F, scene.levels + 1)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 4)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, px, py, gl.GL_RED, gl.GL_FLOAT, level0)
    return tex


def build_maxmip(scene: Scene, heights_tex: int) -> int:
    """The max mips of the height texture by the reduction pass, levels 1..L: level 1 the max of
    2 x 2 leaf cells (per surface model), each level above the max of its 2 x 2 children."""
    from OpenGL import GLES3 as gl

    r = renderer()
    px, py = scene.chain_size
    fbo = gl.glGenFramebuffers(1)
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
    gl.glUseProgram(r.reduce.handle)
    gl.glBindVertexArray(r.vao)
    gl.glDisable(gl.GL_CULL_FACE)
    gl.glDisable(gl.GL_DEPTH_TEST)
    gl.glDrawBuffers(1, [gl.GL_COLOR_ATTACHMENT0])
    gl.glUniform1i(r.reduce.loc("uSource"), 0)
    gl.glUniform1i(r.reduce.loc("uWrap"), int(scene.wrap))
    gl.glUniform2i(r.reduce.loc("uCells"), *scene.cells)
    rows, cols = scene.heights.shape
    gl.glActiveTexture(gl.GL_TEXTURE0)
    gl.glBindTexture(gl.GL_TEXTURE_2D, heights_tex)
    try:
        for k in range(1, scene.levels + 1):
            w, h = max(px >> k, 1), max(py >> k, 1)
            gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, heights_tex, k)
            _check_fbo(f"max-mip level {k}")
            gl.glViewport(0, 0, w, h)
            # sample only level k-1: no feedback loop with level k (texelFetch's lod counts from the base level)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, k - 1)
            gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, k - 1)
            if k == 1:
                gl.glUniform1i(r.reduce.loc("uReduceMode"), SURFACES[scene.surface])
                gl.glUniform2i(r.reduce.loc("uSourceSize"), cols, rows)
            else:
                gl.glUniform1i(r.reduce.loc("uReduceMode"), 2)
                gl.glUniform2i(r.reduce.loc("uSourceSize"), max(px >> (k - 1), 1), max(py >> (k - 1), 1))
            gl.glDrawArrays(gl.GL_TRIANGLES, 0, 3)
    finally:
        gl.glBindTexture(gl.GL_TEXTURE_2D, heights_tex)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_BASE_LEVEL, 0)
        gl.glTexParameteri(gl.GL_TEXTURE_2D, gl.GL_TEXTURE_MAX_LEVEL, scene.levels)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
    return heights_tex


def read_chain(scene: Scene, chain: int) -> list[np.ndarray]:
    """Read every level of the height texture back (float32, row 0 = south, VOID_HEIGHT void):
    level 0 the samples (padded), levels 1.. the max mips."""
    from OpenGL import GLES3 as gl

    fbo = gl.glGenFramebuffers(1)
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
    out = []
    px, py = scene.chain_size
    for k in range(scene.levels + 1):
        w, h = max(px >> k, 1), max(py >> k, 1)
        gl.glFramebufferTexture2D(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0, gl.GL_TEXTURE_2D, chain, k)
        _check_fbo(f"read level {k}")
        gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0)
        buf = np.empty((h, w, 4), np.float32)
        gl.glReadPixels(0, 0, w, h, gl.GL_RGBA, gl.GL_FLOAT, buf)
        out.append(buf[..., 0].copy())
    gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
    gl.glDeleteFramebuffers(1, [fbo])
    return out


def upload_colour(colour: np.ndarray | None, shape: tuple[int, int]) -> int:
    """RGBA8 colour texture (unit 2), north-up input flipped to row 0 = south."""
    from OpenGL import GLES3 as gl

    rows, cols = shape
    if colour is None:
        data = np.full((1, 1, 4), 255, np.uint8)
    else:
        c = np.asarray(colour)
        if c.shape[:2] != (rows, cols) or c.ndim != 3 or c.shape[2] not in (3, 4) or c.dtype != np.uint8:
            raise RenderError(f"colour must be uint8 {rows} x {cols} x 3|4 like the heights, got {c.dtype} {c.shape}")
        if c.shape[2] == 3:
            c = np.concatenate([c, np.full(c.shape[:2] + (1,), 255, np.uint8)], axis=2)
        data = np.ascontiguousarray(c[::-1])
    tex = _texture(data.shape[1], data.shape[0], gl.GL_RGBA8)
    gl.glPixelStorei(gl.GL_UNPACK_ALIGNMENT, 1)
    gl.glTexSubImage2D(gl.GL_TEXTURE_2D, 0, 0, 0, data.shape[1], data.shape[0], gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, data)
    return tex


def draw_box(scene: Scene) -> tuple[np.ndarray, np.ndarray]:
    """The box drawn: the ray box padded so that no pixel along its silhouette is lost (texels)."""
    margin = 0.01 * float(np.max(scene.box_max - scene.box_min)) + 0.5
    return scene.box_min - margin, scene.box_max + margin


def set_raycast_uniforms(prog, scene: Scene, cam: Camera, size: tuple[int, int], vp: np.ndarray,
                         has_colour: bool, debug: str, heat_max: float) -> bool:
    """Every uniform of raycast.fragment.glsl / box.vertex.glsl; returns whether the eye is inside."""
    from OpenGL import GLES3 as gl

    f32 = lambda m: np.ascontiguousarray(m.astype(np.float32))  # noqa: E731
    rows, cols = scene.heights.shape
    draw_min, draw_max = draw_box(scene)
    u = prog.loc
    gl.glUniform1i(u("uHeights"), 0)
    gl.glUniform1i(u("uColour"), 2)
    gl.glUniform1i(u("uHasColour"), int(has_colour))
    gl.glUniform2i(u("uSize"), cols, rows)
    gl.glUniform2i(u("uCells"), *scene.cells)
    gl.glUniform2i(u("uChainSize"), *scene.chain_size)
    gl.glUniform1i(u("uLevels"), scene.levels)
    gl.glUniform1f(u("uHeightScale"), 1.0)
    gl.glUniform1i(u("uSurface"), SURFACES[scene.surface])
    gl.glUniform1i(u("uMode"), MODES[scene.mode])
    gl.glUniform1i(u("uWrap"), int(scene.wrap))
    gl.glUniform3f(u("uBoxMin"), *scene.box_min)
    gl.glUniform3f(u("uBoxMax"), *scene.box_max)
    gl.glUniform3f(u("uDrawMin"), *draw_min)
    gl.glUniform3f(u("uDrawMax"), *draw_max)
    gl.glUniform1i(u("uMaxSteps"), scene.max_steps)
    gl.glUniform1i(u("uClassicSteps"), scene.classic_steps)
    gl.glUniformMatrix4fv(u("uViewProj"), 1, gl.GL_TRUE, f32(vp))
    gl.glUniformMatrix4fv(u("uInvViewProj"), 1, gl.GL_TRUE, f32(np.linalg.inv(vp)))
    gl.glUniform2f(u("uViewport"), float(size[0]), float(size[1]))
    gl.glUniform3f(u("uCameraTexel"), *cam.eye)
    gl.glUniform1i(u("uOrtho"), int(cam.projection == "orthographic"))
    gl.glUniform3f(u("uViewDir"), *cam.forward)
    gl.glUniform1i(u("uShadowMode"), SHADOWS[scene.shadows])
    gl.glUniform1i(u("uLightKind"), 0 if scene.light_kind == "sun" else 1)
    gl.glUniform3f(u("uLightTexel"), *scene.light)
    gl.glUniform1f(u("uAmbient"), scene.ambient)
    gl.glUniform1f(u("uTranslucency"), scene.translucency)
    gl.glUniform1f(u("uPenumbraK"), scene.penumbra_k)
    gl.glUniform1f(u("uPenumbraMinT"), scene.penumbra_min_t)
    gl.glUniform1i(u("uWater"), int(scene.water))
    gl.glUniform1f(u("uWaterLevel"), scene.water_level)
    gl.glUniform3f(u("uWaterColour"), *scene.water_colour)
    gl.glUniform1f(u("uWaterTint"), scene.water_tint)
    gl.glUniform1i(u("uDebug"), DEBUG[debug])
    gl.glUniform1f(u("uHeatMax"), heat_max)
    return bool(np.all(cam.eye > draw_min) and np.all(cam.eye < draw_max))


def render(heights_texels: np.ndarray, colour: np.ndarray | None, camera: dict, **kwargs) -> RenderResult:
    """Render heights (texels, north-up, NaN void) seen by ``camera`` (a CAMERA.json dict).

    Keyword arguments as for ``_render`` below (mode, surface, size, wrap, debug, ...). Safe to call
    from any thread: the GL work holds the shared EGL context (egl.current()).
    """
    with egl.current():
        return _render(heights_texels, colour, camera, **kwargs)


def _render(heights_texels: np.ndarray, colour: np.ndarray | None, camera: dict, *,
           mode: str = "maxmip", surface: str = "bilinear", size: tuple[int, int] = (320, 200),
           wrap: bool = False, debug: str = "none", classic_steps: int | None = None,
           heat_max: float | None = None, max_steps: int | None = None, repeats: int = 1,
           depth_probe: float | None = None, program: Program | None = None) -> RenderResult:
    """Render heights (texels, north-up, NaN void) seen by ``camera`` (a CAMERA.json dict).

    size: (width, height) pixels. camera may carry ``light`` ({kind: sun|point, direction |
    position, shadows: none|hard|translucent|penumbra, ambient, translucency, penumbra_k}) and
    ``water`` ({level (texels), colour, tint}); its ``exaggeration`` is NOT applied here (the
    caller converts metres to texels, see scenes.load_input). max_steps / classic_steps override
    the iteration budgets (tests of the exhausted counter). repeats: draw the frame that many
    times and report the fastest draw as draw_seconds (benchmarks). depth_probe: clear the depth
    buffer to this value and draw with GL_LESS, so that only fragments whose gl_FragDepth is
    nearer are ``drawn`` (the test of gl_FragDepth). program: draw with this raycast program
    instead of the one specialised for the scene (the unspecialised program in tests, another
    revision's shader in benchmarks); every uniform is set either way.
    """
    from OpenGL import GLES3 as gl

    if debug not in DEBUG:
        raise RenderError(f"debug must be one of {sorted(DEBUG)}, got {debug!r}")
    width, height = int(size[0]), int(size[1])
    if width < 1 or height < 1:
        raise RenderError(f"size must be positive, got {size!r}")
    cam = parse_camera(camera)
    scene = make_scene(heights_texels, camera, mode=mode, surface=surface, wrap=wrap, classic_steps=classic_steps,
                       max_steps=max_steps)
    r = renderer()
    t_start = time.perf_counter()
    textures = []
    fbo = gl.glGenFramebuffers(1)
    rbs = gl.glGenRenderbuffers(5)
    try:
        htex = build_maxmip(scene, upload_heights(scene))   # one texture: samples and their max mips
        textures.append(htex)
        ctex = upload_colour(colour, scene.heights.shape)
        textures.append(ctex)

        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        formats = [gl.GL_RGBA8, gl.GL_RGBA32F, gl.GL_RGBA32F, gl.GL_RGBA32F]
        for i, fmt in enumerate(formats):
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[i])
            gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, width, height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_COLOR_ATTACHMENT0 + i, gl.GL_RENDERBUFFER, rbs[i])
        gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, rbs[4])
        gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, gl.GL_DEPTH_COMPONENT24, width, height)
        gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, gl.GL_DEPTH_ATTACHMENT, gl.GL_RENDERBUFFER, rbs[4])
        attachments = [gl.GL_COLOR_ATTACHMENT0 + i for i in range(4)]
        gl.glDrawBuffers(4, attachments)
        _check_fbo("raycast target")
        gl.glViewport(0, 0, width, height)
        gl.glClearBufferfv(gl.GL_COLOR, 0, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 1, np.array([0, 0, 0, -2], np.float32))  # t = -2: not drawn
        gl.glClearBufferfv(gl.GL_COLOR, 2, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_COLOR, 3, np.zeros(4, np.float32))
        gl.glClearBufferfv(gl.GL_DEPTH, 0, np.array([1.0 if depth_probe is None else depth_probe], np.float32))

        vp = view_projection(cam, (width, height), *draw_box(scene))
        prog = program or r.raycast(specialisation(scene, debug))
        gl.glUseProgram(prog.handle)
        heat_max = float(heat_max or 8.0 * max(scene.levels, 1) * (4 if surface == "bilinear" else 1))
        inside = set_raycast_uniforms(prog, scene, cam, (width, height), vp, colour is not None, debug, heat_max)
        for unit, tex in ((0, htex), (2, ctex)):
            gl.glActiveTexture(gl.GL_TEXTURE0 + unit)
            gl.glBindTexture(gl.GL_TEXTURE_2D, tex)
        gl.glEnable(gl.GL_CULL_FACE)
        gl.glCullFace(gl.GL_FRONT if inside else gl.GL_BACK)
        gl.glEnable(gl.GL_DEPTH_TEST)
        gl.glDepthFunc(gl.GL_LEQUAL if depth_probe is None else gl.GL_LESS)
        gl.glBindVertexArray(r.vao)
        draw_seconds = float("inf")
        for _ in range(max(1, int(repeats))):
            gl.glFinish()
            t_draw = time.perf_counter()
            gl.glDrawArrays(gl.GL_TRIANGLES, 0, 36)
            gl.glFinish()
            draw_seconds = min(draw_seconds, time.perf_counter() - t_draw)

        def read(i: int, fmt, typ, dtype, ch=4) -> np.ndarray:
            gl.glReadBuffer(gl.GL_COLOR_ATTACHMENT0 + i)
            buf = np.empty((height, width, ch), dtype=dtype)
            gl.glReadPixels(0, 0, width, height, fmt, typ, buf)
            return buf[::-1].copy()

        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
        image = read(0, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE, np.uint8)
        ot = read(1, gl.GL_RGBA, gl.GL_FLOAT, np.float32)
        df = read(2, gl.GL_RGBA, gl.GL_FLOAT, np.float32)
        pf = read(3, gl.GL_RGBA, gl.GL_FLOAT, np.float32)
        gl.glFinish()
        seconds = time.perf_counter() - t_start
    finally:
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        gl.glDeleteFramebuffers(1, [fbo])
        gl.glDeleteRenderbuffers(5, rbs)
        if textures:
            gl.glDeleteTextures(len(textures), textures)
        gl.glDisable(gl.GL_CULL_FACE)
        gl.glDisable(gl.GL_DEPTH_TEST)

    drawn = ot[..., 3] > -1.5
    origin, direction = pixel_rays(cam, np.linalg.inv(vp), (width, height))
    origin = np.where(drawn[..., None], ot[..., :3], origin)
    direction = np.where(drawn[..., None], df[..., :3], direction)
    flags = np.rint(pf[..., 3]).astype(np.int64)
    hit = drawn & (flags & 1).astype(bool)
    sky = _sky(direction)
    image[~drawn] = sky[~drawn]
    return RenderResult(
        image=image, origin=origin, direction=direction, hit=hit,
        t=np.where(hit, ot[..., 3], np.nan).astype(np.float32),
        position=np.where(hit[..., None], pf[..., :3], np.nan).astype(np.float32),
        fetches=np.where(drawn, df[..., 3], 0).astype(np.int32),
        exhausted=drawn & ((flags >> 1) & 1).astype(bool),
        water=drawn & ((flags >> 2) & 1).astype(bool),
        light=np.where(drawn, (flags >> 3) / 1000.0, 1.0).astype(np.float32),
        drawn=drawn, scene=scene, gl_renderer=r.ctx.renderer, seconds=seconds, draw_seconds=draw_seconds,
        heat_max=heat_max,
    )


def _sky(d: np.ndarray) -> np.ndarray:
    """sky() of raycast.fragment.glsl for the pixels the box does not cover (uint8 RGBA)."""
    s = np.clip(d[..., 2:3], 0.0, 1.0)
    rgb = (1 - s) * np.array([0.75, 0.82, 0.90]) + s * np.array([0.30, 0.48, 0.78])
    out = np.empty(d.shape[:2] + (4,), np.uint8)
    out[..., :3] = np.clip(np.rint(rgb * 255), 0, 255).astype(np.uint8)
    out[..., 3] = 255
    return out


def render_thumbnail(tileset_dir: str | Path, size: tuple[int, int] = (320, 200)) -> bytes:
    """PNG bytes of a tile set seen obliquely from the south, sunlit with hard shadows.

    Uses the finest zoom whose mosaic fits 1024^2 texels and a vertical exaggeration of 2.
    """
    from .scenes import default_camera, load_input

    heights, colour, info = load_input(Path(tileset_dir), max_texels=1024 * 1024, exaggeration=2.0)
    cam = default_camera(heights, size)
    cam["light"] = {"kind": "sun", "direction": [-0.5, -0.4, 0.75], "shadows": "hard"}
    result = render(heights, colour, cam, mode="maxmip", surface="bilinear", size=size, wrap=info.get("wrap", False))
    return result.png_bytes()
