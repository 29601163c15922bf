"""What residency needs of a camera, and the screen-space error metric: a port of
``web/src/stream/view.ts`` with the parts of ``web/src/camera.ts`` it uses (the orbit view, the
gl-matrix lookAt / perspective / ortho matrices, column-major like gl-matrix).

All positions in the streaming frame (max-zoom texels, x east, y north, z up). Perspective: a
texel of t frame units whose nearest point is at distance d spans at most t * f / d pixels,
f = height / (2 tan(fovy / 2)); orthographic: t * height / (2 * half_height) pixels.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

DEG = math.pi / 180
GL_EPSILON = 0.000001  # gl-matrix's glMatrix.EPSILON (lookAt's degenerate eye == target)


@dataclass(frozen=True)
class ViewState:
    """camera.ts ViewState in the streaming frame: orbit ``target`` (frame units), eye-to-target
    ``distance`` (frame units), ``azimuth`` (bearing of the eye from the target, degrees clockwise
    from north), ``elevation`` (degrees above the horizontal), ``fovy`` (degrees),
    ``projection`` ("perspective" | "orthographic")."""

    target: tuple[float, float, float]
    distance: float
    azimuth: float
    elevation: float
    fovy: float
    projection: str = "perspective"


@dataclass(frozen=True)
class SceneBox:
    """[0, width] x [0, height] x [zmin, zmax], frame units (sets the far plane)."""

    width: float
    height: float
    zmin: float
    zmax: float


@dataclass(frozen=True)
class StreamCamera:
    """eye (frame units); view_proj: 16 floats column-major, frame -> clip; pixel_scale:
    perspective pixels per radian, orthographic pixels per frame unit; width/height: pixels."""

    eye: tuple[float, float, float]
    view_proj: tuple[float, ...]
    projection: str
    pixel_scale: float
    width: int
    height: int


@dataclass(frozen=True)
class Box3:
    x0: float
    x1: float
    y0: float
    y1: float
    z0: float
    z1: float


def js_hypot(*xs: float) -> float:
    """JavaScript's ``Math.hypot`` as V8 computes it (normalised by the largest value, Kahan
    summation), bit for bit: Python's ``math.hypot`` rounds differently in ~25 % of cases, and
    a last-bit difference in a distance can swap two nodes that tie in request order."""
    a = [abs(x) for x in xs]
    if any(v == math.inf for v in a):
        return math.inf
    if any(math.isnan(v) for v in a):
        return math.nan
    m = max(a, default=0.0)
    if m == 0:
        return 0.0
    s = c = 0.0
    for v in a:
        n = v / m
        summand = n * n - c
        p = s + summand
        c = (p - s) - summand
        s = p
    return math.sqrt(s) * m


def eye_of(v: ViewState) -> tuple[float, float, float]:
    el, az = v.elevation * DEG, v.azimuth * DEG
    t = v.target
    return (t[0] + v.distance * math.cos(el) * math.sin(az),
            t[1] + v.distance * math.cos(el) * math.cos(az),
            t[2] + v.distance * math.sin(el))


def ortho_half_height(v: ViewState) -> float:
    return v.distance * math.tan((v.fovy * DEG) / 2)


def _mul(a: list[float], b: list[float]) -> list[float]:
    """gl-matrix mat4.multiply(out, a, b): a * b, column-major."""
    out = [0.0] * 16
    for c in range(4):
        b0, b1, b2, b3 = b[4 * c], b[4 * c + 1], b[4 * c + 2], b[4 * c + 3]
        for r in range(4):
            out[4 * c + r] = b0 * a[r] + b1 * a[4 + r] + b2 * a[8 + r] + b3 * a[12 + r]
    return out


def look_at(eye, center, up=(0.0, 0.0, 1.0)) -> list[float]:
    """gl-matrix mat4.lookAt, operation for operation."""
    ex, ey, ez = eye
    ux, uy, uz = up
    cx, cy, cz = center
    if abs(ex - cx) < GL_EPSILON and abs(ey - cy) < GL_EPSILON and abs(ez - cz) < GL_EPSILON:
        return [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0]
    z0, z1, z2 = ex - cx, ey - cy, ez - cz
    ln = 1 / math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 * ln, z1 * ln, z2 * ln
    x0, x1, x2 = uy * z2 - uz * z1, uz * z0 - ux * z2, ux * z1 - uy * z0
    ln = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    if not ln:
        x0 = x1 = x2 = 0.0
    else:
        ln = 1 / ln
        x0, x1, x2 = x0 * ln, x1 * ln, x2 * ln
    y0, y1, y2 = z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0
    ln = math.sqrt(y0 * y0 + y1 * y1 + y2 * y2)
    if not ln:
        y0 = y1 = y2 = 0.0
    else:
        ln = 1 / ln
        y0, y1, y2 = y0 * ln, y1 * ln, y2 * ln
    return [x0, y0, z0, 0.0, x1, y1, z1, 0.0, x2, y2, z2, 0.0,
            -(x0 * ex + x1 * ey + x2 * ez), -(y0 * ex + y1 * ey + y2 * ez), -(z0 * ex + z1 * ey + z2 * ez), 1.0]


def _perspective(fovy: float, aspect: float, near: float, far: float) -> list[float]:
    f = 1.0 / math.tan(fovy / 2)
    nf = 1 / (near - far)
    return [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]


def _ortho(left: float, right: float, bottom: float, top: float, near: float, far: float) -> list[float]:
    lr, bt, nf = 1 / (left - right), 1 / (bottom - top), 1 / (near - far)
    return [-2 * lr, 0, 0, 0, 0, -2 * bt, 0, 0, 0, 0, 2 * nf, 0,
            (left + right) * lr, (top + bottom) * bt, (far + near) * nf, 1]


def view_matrix(v: ViewState) -> list[float]:
    return look_at(eye_of(v), v.target)


def projection_matrix(v: ViewState, aspect: float, scene_size: float, shift=(0.0, 0.0)) -> list[float]:
    """camera.ts projectionMatrix: far = distance + 2 scene_size; perspective near =
    max(1e-3 distance, 1e-2); orthographic near -2 scene_size; ``shift`` an NDC lens shift."""
    far = v.distance + 2 * scene_size
    if v.projection == "orthographic":
        hh = ortho_half_height(v)
        p = _ortho(-hh * aspect, hh * aspect, -hh, hh, -2 * scene_size, far)
    else:
        near = max(1e-3 * v.distance, 1e-2)
        p = _perspective(v.fovy * DEG, aspect, near, far)
    if shift[0] == 0 and shift[1] == 0:
        return p
    t = [1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, 1.0, 0, shift[0], shift[1], 0, 1.0]
    return _mul(t, p)


def view_projection(v: ViewState, aspect: float, scene_size: float, shift=(0.0, 0.0)) -> list[float]:
    return _mul(projection_matrix(v, aspect, scene_size, shift), view_matrix(v))


def stream_camera(v: ViewState, width: int, height: int, box: SceneBox, shift=(0.0, 0.0),
                  strict: bool = False) -> StreamCamera:
    """The residency camera of view ``v`` on a width x height pixel canvas (view.ts streamCamera)."""
    if not (width > 0 and height > 0):
        raise ValueError(f"canvas must be positive pixels, got {width} x {height}")
    aspect = width / height
    size = js_hypot(box.width, box.height, box.zmax - box.zmin)
    vp = view_projection(v, aspect, size, shift)
    if v.projection == "orthographic":
        pixel_scale = height / (2 * ortho_half_height(v))
    else:
        tan_half = math.tan((v.fovy * math.pi) / 360)
        pixel_scale = height / (2 * tan_half)
        if strict:
            tx = tan_half * aspect * (1 + abs(shift[0]))
            ty = tan_half * (1 + abs(shift[1]))
            pixel_scale *= 1 + tx * tx + ty * ty
    return StreamCamera(eye_of(v), tuple(vp), v.projection, pixel_scale, width, height)


def projected_texel_px(cam: StreamCamera, texel: float, distance: float) -> float:
    if cam.projection == "orthographic":
        return texel * cam.pixel_scale
    return (texel * cam.pixel_scale) / distance if distance > 0 else math.inf


def closest_distance(p, b: Box3) -> float:
    dx = max(b.x0 - p[0], 0, p[0] - b.x1)
    dy = max(b.y0 - p[1], 0, p[1] - b.y1)
    dz = max(b.z0 - p[2], 0, p[2] - b.z1)
    return js_hypot(dx, dy, dz)


def clip_corners(vp, b: Box3) -> list[float]:
    """The box's eight corners in clip space (x, y, z, w each), in view.ts's corner order."""
    out = []
    for x in (b.x0, b.x1):
        for y in (b.y0, b.y1):
            for z in (b.z0, b.z1):
                for r in range(4):
                    out.append(vp[r] * x + vp[4 + r] * y + vp[8 + r] * z + vp[12 + r])
    return out


def clip_visible(c) -> bool:
    """False only when all eight corners lie outside one clip plane (conservative)."""
    for axis in range(3):
        below = above = True
        for k in range(0, 32, 4):
            v, w = c[k + axis], c[k + 3]
            if not v < -w:
                below = False
            if not v > w:
                above = False
        if below or above:
            return False
    return True


def clip_area_px(cam: StreamCamera, c) -> float:
    """Pixels of the clip corners' screen rectangle clipped to the canvas (all of it where a
    corner is behind the eye)."""
    x0 = y0 = math.inf
    x1 = y1 = -math.inf
    for k in range(0, 32, 4):
        w = c[k + 3]
        if w <= 0:
            return cam.width * cam.height
        nx, ny = c[k] / w, c[k + 1] / w
        x0, x1, y0, y1 = min(x0, nx), max(x1, nx), min(y0, ny), max(y1, ny)
    w = max(0, min(1, x1) - max(-1, x0))
    h = max(0, min(1, y1) - max(-1, y0))
    return (w / 2) * cam.width * (h / 2) * cam.height


__all__ = ["ViewState", "SceneBox", "StreamCamera", "Box3", "eye_of", "ortho_half_height", "view_projection",
           "stream_camera", "projected_texel_px", "closest_distance", "clip_corners", "clip_visible",
           "clip_area_px"]
