"""Camera maths for the headless renderer (heightfield space: texels, x = column, y = row, z up).

Pure numpy, OpenGL conventions (right-handed view space looking down -z, clip z in [-w, w]).
The CAMERA.json fields: ``projection`` ("perspective" | "orthographic"), ``eye``, ``target``,
``up`` (texels, heightfield space), ``fovy_deg`` (perspective, vertical field of view, degrees)
or ``ortho_height`` (orthographic, texels spanned by the image height).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import CameraError
from .scene_params import near_far


@dataclass(frozen=True)
class Camera:
    """A parsed camera; all vectors in texels (heightfield space)."""

    projection: str
    eye: np.ndarray
    target: np.ndarray
    up: np.ndarray
    fovy_deg: float = 45.0
    ortho_height: float = 100.0

    @property
    def forward(self) -> np.ndarray:
        """Unit view direction (eye towards target)."""
        f = self.target - self.eye
        return f / np.linalg.norm(f)


def parse_camera(spec: dict) -> Camera:
    """Validate a CAMERA.json dict into a Camera (raises CameraError naming the bad field)."""
    proj = spec.get("projection", "perspective")
    if proj not in ("perspective", "orthographic"):
        raise CameraError(f"camera.projection must be 'perspective' or 'orthographic', got {proj!r}")

    def vec(name: str, default=None) -> np.ndarray:
        v = spec.get(name, default)
        if v is None:
            raise CameraError(f"camera.{name} is required (3 numbers, texels)")
        try:
            a = np.asarray(v, dtype=np.float64)
        except (TypeError, ValueError):
            raise CameraError(f"camera.{name} must be 3 finite numbers, got {v!r}") from None
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise CameraError(f"camera.{name} must be 3 finite numbers, got {v!r}")
        return a

    eye, target, up = vec("eye"), vec("target"), vec("up", [0.0, 0.0, 1.0])
    f = target - eye
    if np.linalg.norm(f) == 0:
        raise CameraError(f"camera.eye equals camera.target ({eye.tolist()})")
    if np.linalg.norm(np.cross(f, up)) < 1e-9 * np.linalg.norm(f) * max(np.linalg.norm(up), 1e-300):
        raise CameraError(f"camera.up {up.tolist()} is parallel to the view direction {f.tolist()}")
    def num(name: str, default: float) -> float:
        try:
            return float(spec.get(name, default))
        except (TypeError, ValueError):
            raise CameraError(f"camera.{name} must be a number, got {spec.get(name)!r}") from None

    fovy = num("fovy_deg", 45.0)
    if proj == "perspective" and not 0.0 < fovy < 179.0:
        raise CameraError(f"camera.fovy_deg must be in (0, 179), got {fovy}")
    oh = num("ortho_height", 100.0)
    if proj == "orthographic" and not oh > 0.0:
        raise CameraError(f"camera.ortho_height must be > 0 texels, got {oh}")
    return Camera(proj, eye, target, up, fovy, oh)


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """World (heightfield) -> view matrix, 4x4 float64."""
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fovy_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL perspective projection, 4x4 float64."""
    f = 1.0 / np.tan(np.radians(fovy_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orthographic(height: float, aspect: float, near: float, far: float) -> np.ndarray:
    """OpenGL orthographic projection spanning ``height`` texels vertically, 4x4 float64."""
    w, h = height * aspect / 2.0, height / 2.0
    m = np.eye(4)
    m[0, 0], m[1, 1] = 1.0 / w, 1.0 / h
    m[2, 2], m[2, 3] = -2.0 / (far - near), -(far + near) / (far - near)
    return m


def view_projection(cam: Camera, size: tuple[int, int], box_min: np.ndarray, box_max: np.ndarray) -> np.ndarray:
    """The view-projection matrix with near/far planes enclosing the (drawn) box (float64 4x4).

    far is twice the farthest corner's depth, near half the eye's distance to the box surface
    (clamped to [1e-5, 1e-2] x far; orthographic: 0): both planes stay well clear of the box in
    float32 clip space, so the rasteriser never drops a pixel along the box silhouette. The rule
    and its coefficients: ``scene_params.near_far`` (web/shaders/scene.json ``nearFar``).
    """
    width, height = size
    view = look_at(cam.eye, cam.target, cam.up)
    ortho = cam.projection == "orthographic"
    near, far = near_far(cam.eye, cam.forward, box_min, box_max, ortho)
    if ortho:
        return orthographic(cam.ortho_height, width / height, near, far) @ view
    return perspective(cam.fovy_deg, width / height, near, far) @ view


def pixel_rays(cam: Camera, inv_view_proj: np.ndarray, size: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (origin, unit direction), H x W x 3 float32, row 0 = TOP of the image.

    The same arithmetic as primaryRay() in stream.fragment.glsl, in float32; used for the pixels
    the box does not cover (the shader writes the others).
    """
    width, height = size
    inv = inv_view_proj.astype(np.float32)
    px = (np.arange(width, dtype=np.float32) + 0.5) / np.float32(width) * 2 - 1
    py = (np.arange(height, dtype=np.float32) + 0.5) / np.float32(height) * 2 - 1
    X, Y = np.meshgrid(px, py[::-1])   # image row 0 is the top: largest NDC y

    def unproject(z: float) -> np.ndarray:
        p = np.stack([X, Y, np.full_like(X, z), np.ones_like(X)], axis=-1) @ inv.T
        return p[..., :3] / p[..., 3:4]

    pn, pf = unproject(-1.0), unproject(1.0)
    eye = cam.eye.astype(np.float32)
    if cam.projection == "orthographic":
        d = cam.forward.astype(np.float32)
        o = pn - d * ((pn - eye) @ d)[..., None]
        return o.astype(np.float32), np.broadcast_to(d, o.shape).astype(np.float32)
    d = pf - eye
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    return np.broadcast_to(eye, d.shape).astype(np.float32), d.astype(np.float32)
