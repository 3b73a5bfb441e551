"""Grey camera frames of a procedurally textured world, for testing the VO (numpy only).

The world (W, z up, docs/design.md section 2) is a textured ground plane ``z = 0`` plus textured
axis-aligned boxes. The texture is precomputed once (:func:`make_world`): multi-octave value noise
overlaid with random rectangles of random grey, whose corners give FAST/ORB plenty to find. A frame
(:func:`render_frame`) casts one ray per pixel of a pinhole camera (OpenCV frame C) posed by
``T_WC``: ray-plane intersections for the ground and slab tests for the boxes (only over each box's
screen rectangle), bilinear texture lookup, a shade per box face, then exposure gain, Gaussian
pixel noise and an optional directional motion blur. Distortion of the camera model is ignored
(frames are ideal pinhole images); use a ``CameraModel`` without distortion with them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..dataset import CameraModel
from ..errors import InputError


@dataclass(frozen=True)
class World:
    """Precomputed texture [0..1] over ``extent_m`` (square, centred on the W origin) and boxes."""

    texture: np.ndarray  # (N, N) float32, grey in [0, 1]
    extent_m: float  # side of the textured ground square [m]
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 6)))  # (n,6) xmin ymin zmin xmax ymax zmax [m]
    sky: float = 0.75  # grey of rays that hit nothing [0..1]
    wrap: bool = False  # True: the ground texture repeats every extent_m (an endless plane); False: clamped

    @property
    def texel_m(self) -> float:
        return self.extent_m / self.texture.shape[0]


def default_camera(width: int = 752, height: int = 480) -> CameraModel:
    """EuRoC-like cam0 intrinsics without distortion (752 x 480)."""
    return CameraModel(width, height, 458.654, 457.296, 367.215, 248.375, "radtan", (0.0, 0.0, 0.0, 0.0))


def _upsample(grid: np.ndarray, n: int) -> np.ndarray:
    """Bilinear upsampling of a periodic-free coarse grid (g,g) to (n,n) by interpolation matrices."""
    g = grid.shape[0]
    s = np.linspace(0, g - 1, n)
    i0 = np.clip(np.floor(s).astype(int), 0, g - 2)
    f = (s - i0).astype(np.float32)
    A = np.zeros((n, g), np.float32)
    A[np.arange(n), i0] = 1 - f
    A[np.arange(n), i0 + 1] = f
    return A @ grid.astype(np.float32) @ A.T


def make_world(seed: int, extent_m: float = 60.0, texels: int = 2048, n_rects: int = 40000,
               n_boxes: int = 10, box_area_m: float = 20.0, box_size_m: tuple[float, float] = (0.5, 3.0),
               box_height_m: tuple[float, float] = (0.5, 3.0), wrap: bool = False) -> World:
    """A textured ground square of side ``extent_m`` and ``n_boxes`` textured boxes (sides and heights
    drawn uniformly from the given ranges) placed within ``box_area_m`` of the origin.
    ``wrap``: the ground texture tiles the whole plane (for flights longer than ``extent_m``).
    Same seed, same world."""
    rng = np.random.default_rng(seed)
    tex = np.zeros((texels, texels), np.float32)
    amp = 0.5
    for g in (8, 16, 32, 64, 128, 256, 512):
        tex += amp * _upsample(rng.random((g, g)), texels)
        amp *= 0.75
    tex = (tex - tex.min()) / (tex.max() - tex.min())
    # rectangles with strong corners, 4 cm to 60 cm, aspect 1:2 at most, at random angles (axis-aligned
    # ones make every corner look alike to an upright descriptor)
    side = np.exp(rng.uniform(np.log(0.04), np.log(0.6), n_rects)) / (extent_m / texels)
    aspect = np.exp(rng.uniform(-0.7, 0.7, n_rects))
    half = np.column_stack([side * aspect, side / aspect]) / 2
    centre = rng.uniform(0, texels, (n_rects, 2))
    angle = rng.uniform(0, np.pi, n_rects)
    grey = rng.random(n_rects).astype(np.float32)
    alpha = rng.uniform(0.4, 0.85, n_rects).astype(np.float32)  # the noise shows through: corners differ
    for k in range(n_rects):
        _draw_rect(tex, centre[k], half[k], angle[k], grey[k], alpha[k])
    boxes = np.zeros((n_boxes, 6))
    if n_boxes:
        c = rng.uniform(-box_area_m / 2, box_area_m / 2, (n_boxes, 2))
        dims = np.column_stack([rng.uniform(*box_size_m, (n_boxes, 2)), rng.uniform(*box_height_m, n_boxes)])
        boxes[:, 0:2] = c - dims[:, :2] / 2
        boxes[:, 3:5] = c + dims[:, :2] / 2
        boxes[:, 2] = 0.0
        boxes[:, 5] = dims[:, 2]
    return World(np.ascontiguousarray(tex, np.float32), float(extent_m), boxes, wrap=bool(wrap))


def sample_texture(tex: np.ndarray, x: np.ndarray, y: np.ndarray, wrap: bool = False) -> np.ndarray:
    """Bilinear lookup at texel coordinates (x, y), clamped at the border (``wrap``: periodic)."""
    n = tex.shape[0]
    if wrap:
        return _sample_wrapped(tex, x, y)
    x = np.clip(x, np.float32(0), np.float32(n - 1.001))
    y = np.clip(y, np.float32(0), np.float32(n - 1.001))
    x0f = np.floor(x)
    y0f = np.floor(y)
    fx = x - x0f
    fy = y - y0f
    flat = tex.ravel()
    i = y0f.astype(np.int32) * np.int32(n) + x0f.astype(np.int32)
    top = flat[i] * (1 - fx) + flat[i + 1] * fx
    bot = flat[i + n] * (1 - fx) + flat[i + n + 1] * fx
    return top * (1 - fy) + bot * fy


_PAIR_CACHE: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _texel_pairs(tex: np.ndarray) -> np.ndarray:
    """The periodic texture padded by one row and column, each texel paired (complex64) with its
    right neighbour, so one gather fetches both: half the random memory reads (cached)."""
    hit = _PAIR_CACHE.get(id(tex))
    if hit is not None and hit[0] is tex:
        return hit[1]
    pad = np.pad(tex, ((0, 1), (0, 1)), mode="wrap").ravel()
    pair = np.empty(pad.size, np.complex64)
    pair.real = pad
    pair.imag = np.r_[pad[1:], pad[:1]]
    _PAIR_CACHE.clear()
    _PAIR_CACHE[id(tex)] = (tex, pair)
    return pair


def _sample_wrapped(tex: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Bilinear lookup at texel coordinates (x, y) of a periodic texture (period n texels).
    Non-finite coordinates give an arbitrary texel (the caller masks them)."""
    n = tex.shape[0]
    pair = _texel_pairs(tex)
    with np.errstate(invalid="ignore"):
        xf, yf = np.floor(x), np.floor(y)
        fx, fy = x - xf, y - yf
        xi, yi = xf.astype(np.int32), yf.astype(np.int32)
    if n & (n - 1) == 0:
        xi &= np.int32(n - 1)
        yi &= np.int32(n - 1)
    else:
        xi %= np.int32(n)
        yi %= np.int32(n)
    i = yi * np.int32(n + 1) + xi
    t = pair[i]
    b = pair[i + (n + 1)]
    top = t.real + (t.imag - t.real) * fx
    bot = b.real + (b.imag - b.real) * fx
    return top + (bot - top) * fy


def _screen_rect(T_WC: np.ndarray, cam: CameraModel, corners: np.ndarray) -> tuple[int, int, int, int] | None:
    """Screen rectangle (u0, u1, v0, v1), inclusive, that a convex set of corners can cover."""
    p_C = (corners - T_WC[:3, 3]) @ T_WC[:3, :3]
    if (p_C[:, 2] <= 0.05).all():
        return None
    if (p_C[:, 2] <= 0.05).any():
        return 0, cam.width - 1, 0, cam.height - 1
    u = cam.fx * p_C[:, 0] / p_C[:, 2] + cam.cx
    v = cam.fy * p_C[:, 1] / p_C[:, 2] + cam.cy
    u0, u1 = int(max(0, np.floor(u.min()))), int(min(cam.width - 1, np.ceil(u.max())))
    v0, v1 = int(max(0, np.floor(v.min()))), int(min(cam.height - 1, np.ceil(v.max())))
    if u0 > u1 or v0 > v1:
        return None
    return u0, u1, v0, v1


def _draw_rect(tex: np.ndarray, centre: np.ndarray, half: np.ndarray, angle: float, grey: float, alpha: float) -> None:
    """Blend a rotated rectangle (half sides ``half`` [texels]) into ``tex`` in place."""
    r = float(np.hypot(*half)) + 1
    n = tex.shape[0]
    x0, x1 = int(max(0, centre[0] - r)), int(min(n, centre[0] + r + 1))
    y0, y1 = int(max(0, centre[1] - r)), int(min(n, centre[1] + r + 1))
    if x0 >= x1 or y0 >= y1:
        return
    y, x = np.mgrid[y0:y1, x0:x1]
    c, s = np.cos(angle), np.sin(angle)
    dx, dy = x - centre[0], y - centre[1]
    inside = (np.abs(c * dx + s * dy) <= half[0]) & (np.abs(-s * dx + c * dy) <= half[1])
    patch = tex[y0:y1, x0:x1]
    patch[inside] = (1 - alpha) * patch[inside] + alpha * grey


_NOISE_CACHE: dict[int, np.ndarray] = {}


def _noise(rng: np.random.Generator, n: int) -> np.ndarray:
    """n standard normal samples: a random window of a cached bank (drawing 360k normals per frame
    would cost more than the rendering; neighbouring frames get unrelated windows)."""
    bank = _NOISE_CACHE.get(n)
    if bank is None:
        bank = np.random.default_rng(12345).standard_normal(2 * n + 4096, dtype=np.float32)
        _NOISE_CACHE.clear()
        _NOISE_CACHE[n] = bank
    o = int(rng.integers(0, n + 4096))
    return bank[o:o + n]


def _ground(T_WC: np.ndarray, camera: CameraModel, world: World) -> tuple[np.ndarray, np.ndarray]:
    """Texture and depth (ray parameter) of the ground plane z = 0 for every pixel.

    The pixel -> ground map is a homography, so the texel coordinates are ratios of sums of a row
    and a column term: a few operations per pixel."""
    R, c = T_WC[:3, :3], T_WC[:3, 3]
    u = (np.arange(camera.width) - camera.cx) / camera.fx
    v = (np.arange(camera.height) - camera.cy) / camera.fy
    # d = R [u v 1]; for each W axis a: d_a = R[a,0] u + R[a,1] v + R[a,2]
    def axis(a):
        return (R[a, 0] * u).astype(np.float32)[None, :], (R[a, 1] * v + R[a, 2]).astype(np.float32)[:, None]

    zu, zv = axis(2)
    dz = zu + zv
    hit = (dz < -1e-6) & (c[2] > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.float32(-c[2]) / dz
    k = world.texture.shape[0] / world.extent_m
    half = world.extent_m / 2
    xu, xv = axis(0)
    yu, yv = axis(1)
    x = (xu + xv) * (t * np.float32(k)) + np.float32((c[0] + half) * k)
    y = (yu + yv) * (t * np.float32(k)) + np.float32((c[1] + half) * k)
    img = np.where(hit, sample_texture(world.texture, x, y, world.wrap), np.float32(world.sky)).ravel()
    depth = np.where(hit, t, np.float32(np.inf)).ravel()
    return img, depth


def render_frame(T_WC: np.ndarray, camera: CameraModel, world: World, rng: np.random.Generator | None = None,
                 noise_sigma: float = 1.5, exposure_jitter: float = 0.0, blur_px: int = 0) -> np.ndarray:
    """Grey uint8 image (height x width) seen by a pinhole camera posed by ``T_WC`` (C in W).

    ``noise_sigma`` Gaussian pixel noise [grey levels] and ``exposure_jitter`` (relative gain
    standard deviation) need ``rng``; ``blur_px`` averages that many pixels along the image rows.
    """
    T_WC = np.asarray(T_WC, float)
    if T_WC.shape != (4, 4) or not np.isfinite(T_WC).all():
        raise InputError(f"render_frame: T_WC must be a finite 4x4 matrix, got shape {T_WC.shape}")
    img, depth = _ground(T_WC, camera, world)
    for bi, box in enumerate(world.boxes):
        _draw_box(world, box, bi, T_WC, camera, img, depth)
    if rng is not None and exposure_jitter > 0:
        img *= np.float32(1.0 + exposure_jitter * rng.standard_normal())
    out = img.reshape(camera.height, camera.width) * np.float32(255.0)
    if blur_px > 1:
        cs = np.cumsum(np.pad(out, ((0, 0), (blur_px, 0)), mode="edge"), axis=1, dtype=np.float32)
        out = (cs[:, blur_px:] - cs[:, :-blur_px]) / np.float32(blur_px)
    if rng is not None and noise_sigma > 0:
        out += np.float32(noise_sigma) * _noise(rng, out.size).reshape(out.shape)
    return np.clip(out + np.float32(0.5), 0, 255).astype(np.uint8)


def _draw_box(world: World, box: np.ndarray, bi: int, T_WC: np.ndarray, cam: CameraModel,
              img: np.ndarray, depth: np.ndarray) -> None:
    """Draw the (at most three) faces of a box that face the camera, each over its own screen
    rectangle. Each face is a plane, so as for the ground the ray parameter and the two in-face
    coordinates are sums of a row and a column term; a pixel is drawn where it is nearer."""
    c = T_WC[:3, 3]
    for a in range(3):
        if box[a] <= c[a] <= box[a + 3]:
            continue
        plane = box[a] if c[a] < box[a] else box[a + 3]
        b1, b2 = [x for x in range(3) if x != a]
        corners = np.zeros((4, 3))
        corners[:, a] = plane
        corners[:, b1] = [box[b1], box[b1], box[b1 + 3], box[b1 + 3]]
        corners[:, b2] = [box[b2], box[b2 + 3], box[b2], box[b2 + 3]]
        rect = _screen_rect(T_WC, cam, corners)
        if rect is not None:
            _draw_face(world, box, bi, a, plane, T_WC, cam, rect, img, depth)


def _draw_face(world: World, box: np.ndarray, bi: int, a: int, plane: float, T_WC: np.ndarray,
               cam: CameraModel, rect: tuple[int, int, int, int], img: np.ndarray, depth: np.ndarray) -> None:
    u0, u1, v0, v1 = rect
    R, c = T_WC[:3, :3], T_WC[:3, 3]
    u = (np.arange(u0, u1 + 1) - cam.cx) / cam.fx
    v = (np.arange(v0, v1 + 1) - cam.cy) / cam.fy

    def ray(i):
        return (R[i, 0] * u).astype(np.float32)[None, :], (R[i, 1] * v + R[i, 2]).astype(np.float32)[:, None]

    img2 = img.reshape(cam.height, cam.width)[v0:v1 + 1, u0:u1 + 1]
    dep2 = depth.reshape(cam.height, cam.width)[v0:v1 + 1, u0:u1 + 1]
    b1, b2 = [x for x in range(3) if x != a]
    da_u, da_v = ray(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.float32(plane - c[a]) / (da_u + da_v)
    d1_u, d1_v = ray(b1)
    d2_u, d2_v = ray(b2)
    p1 = np.float32(c[b1]) + t * (d1_u + d1_v)
    p2 = np.float32(c[b2]) + t * (d2_u + d2_v)
    hit = (t > 0.05) & (t < dep2) & (p1 >= box[b1]) & (p1 <= box[b1 + 3]) & (p2 >= box[b2]) & (p2 <= box[b2 + 3])
    if not hit.any():
        return
    k = np.float32(world.texture.shape[0] / world.extent_m)
    n2 = np.float32(world.texture.shape[0] - 2)
    off = np.float32(5.0 + 3.7 * bi + 11.0 * a)
    g = sample_texture(world.texture, ((p1[hit] + off) * k) % n2, ((p2[hit] + off) * k) % n2)
    img2[hit] = g * np.float32((0.85, 0.7, 1.0)[a])
    dep2[hit] = t[hit]
