"""The one skeleton renderer: linked cylinders (capsules, paper §8) seen by a pinhole camera.

It ray-casts the capsules and marker discs of a :class:`~handeyed.vision.layout.HandGeometry`
into a depth buffer (vectorised per capsule over its bounding box, no per-pixel Python), then
shades them (Lambert plus ambient). Three uses share it: the pose prompt
(:func:`render_prompt`: a thin skeleton on a plain background), the synthetic camera (the
gloved hand with markers, :mod:`handeyed.vision.synthetic`) and the live view
(:func:`render_live`: the calibrated skeleton beside the video frame, paper Figure 7).
Images are ``H×W×3`` uint8 BGR arrays.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from handeyed.errors import VisionError
from handeyed.vision.camera import PinholeCamera
from handeyed.vision.layout import COLOURS, MARKER_NAMES, MARKER_RADIUS, MARKERS, HandGeometry

#: id-buffer values: -1 background, 0..N-1 capsules, MARKER_ID0 + k marker k.
MARKER_ID0 = 1000
#: Markers float this far (mm) above the surface so the depth test keeps them on top.
_MARKER_LIFT = 0.5


@dataclass(frozen=True, slots=True, eq=False)
class Render:
    """A rendered image (``H×W×3`` float32, 0..255 BGR, before noise), its id and depth buffers.

    ``ids``: int16, -1 background, capsule index, or ``MARKER_ID0 + marker index``;
    ``depth``: ray distance in mm (inf for background).
    """

    image: np.ndarray
    ids: np.ndarray
    depth: np.ndarray

    def marker_pixels(self, name: str) -> np.ndarray:
        """(x, y) pixel coordinates (N×2) where marker ``name`` is visible."""
        ys, xs = np.nonzero(self.ids == MARKER_ID0 + MARKER_NAMES.index(name))
        return np.column_stack([xs, ys]).astype(float)


def _pixel_rays(camera: PinholeCamera) -> np.ndarray:
    ys, xs = np.mgrid[0 : camera.height, 0 : camera.width]
    uv = np.column_stack([xs.ravel() + 0.0, ys.ravel() + 0.0])
    return camera.rays(uv).reshape(camera.height, camera.width, 3)


def _bbox(
    camera: PinholeCamera, pts: np.ndarray, radius: float
) -> tuple[int, int, int, int] | None:
    uv, z = camera.project(pts)
    if np.any(z <= radius):
        return None  # behind or through the camera: not drawn
    pad = camera.fx * radius / float(z.min()) + 2.0
    x0 = int(max(0, np.floor(uv[:, 0].min() - pad)))
    x1 = int(min(camera.width, np.ceil(uv[:, 0].max() + pad) + 1))
    y0 = int(max(0, np.floor(uv[:, 1].min() - pad)))
    y1 = int(min(camera.height, np.ceil(uv[:, 1].max() + pad) + 1))
    if x0 >= x1 or y0 >= y1:
        return None
    return x0, x1, y0, y1


def _capsule_hit(
    ro: np.ndarray, rd: np.ndarray, pa: np.ndarray, pb: np.ndarray, r: float
) -> tuple[np.ndarray, np.ndarray]:
    """Ray distances (inf on a miss) and unit normals where rays ``ro + t·rd`` hit a capsule."""
    ba = pb - pa
    oa = ro - pa
    baba = ba @ ba
    bard = rd @ ba
    baoa = oa @ ba
    rdoa = rd @ oa
    oaoa = oa @ oa
    a = baba - bard * bard
    b = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r * r * baba
    h = b * b - a * c
    t = np.full(len(rd), np.inf)
    hit = h >= 0
    with np.errstate(divide="ignore", invalid="ignore"):
        t_body = (-b - np.sqrt(np.where(hit, h, 0.0))) / a
    y = baoa + t_body * bard
    body = hit & (y > 0) & (y < baba) & (t_body > 0)
    t[body] = t_body[body]
    # The rounded ends: a sphere at whichever end the cylinder solution fell beyond.
    rest = hit & ~body
    oc = np.where((y <= 0)[:, None], oa, ro - pb)
    bs = np.einsum("ij,ij->i", rd, oc)
    cs = np.einsum("ij,ij->i", oc, oc) - r * r
    hs = bs * bs - cs
    cap = rest & (hs > 0)
    t_cap = -bs - np.sqrt(np.where(cap, hs, 0.0))
    cap &= t_cap > 0
    t[cap] = t_cap[cap]
    p = ro + rd * np.where(np.isfinite(t), t, 0.0)[:, None]
    q = p - pa
    s = np.clip((q @ ba) / baba, 0.0, 1.0)
    n = (q - s[:, None] * ba) / r
    return t, n


def render_geometry(
    geom: HandGeometry,
    camera: PinholeCamera,
    *,
    albedo: Mapping[str, tuple[float, float, float]] | tuple[float, float, float],
    background: np.ndarray | tuple[float, float, float],
    light: np.ndarray | None = None,
    ambient: float = 0.35,
    markers: bool = True,
    marker_radius: float = MARKER_RADIUS,
) -> Render:
    """Ray-cast ``geom`` through ``camera`` and shade it.

    ``albedo`` is one BGR colour for every capsule, or a colour per capsule part prefix
    (``"index"``, ``"cuff"`` …, key ``"*"`` the default). ``background`` is a BGR colour or an
    ``H×W×3`` image. ``light`` is a unit direction toward the light (hand frame); by default
    from above the camera. ``marker_radius`` is a fraction of hand length.
    """
    h, w = camera.height, camera.width
    rays = _pixel_rays(camera)
    ro = camera.centre
    depth = np.full((h, w), np.inf)
    ids = np.full((h, w), -1, np.int16)
    normal = np.zeros((h, w, 3))
    for i in range(len(geom.cap_r)):
        r = float(geom.cap_r[i])
        box = _bbox(camera, np.vstack([geom.cap_a[i], geom.cap_b[i]]), r)
        if box is None:
            continue
        x0, x1, y0, y1 = box
        rd = rays[y0:y1, x0:x1].reshape(-1, 3)
        t, n = _capsule_hit(ro, rd, geom.cap_a[i], geom.cap_b[i], r)
        zb = depth[y0:y1, x0:x1].reshape(-1)
        win = t < zb
        zb[win] = t[win]
        depth[y0:y1, x0:x1] = zb.reshape(y1 - y0, x1 - x0)
        ib = ids[y0:y1, x0:x1].reshape(-1)
        ib[win] = i
        ids[y0:y1, x0:x1] = ib.reshape(y1 - y0, x1 - x0)
        nb = normal[y0:y1, x0:x1].reshape(-1, 3)
        nb[win] = n[win]
        normal[y0:y1, x0:x1] = nb.reshape(y1 - y0, x1 - x0, 3)
    if markers:
        rho = marker_radius * geom.hand_length
        for k in range(len(MARKER_NAMES)):
            nrm = geom.marker_normal[k]
            centre = geom.marker_pos[k] + nrm * _MARKER_LIFT
            box = _bbox(camera, centre[None, :], rho)
            if box is None:
                continue
            x0, x1, y0, y1 = box
            rd = rays[y0:y1, x0:x1].reshape(-1, 3)
            facing = rd @ nrm
            with np.errstate(divide="ignore", invalid="ignore"):
                t = ((centre - ro) @ nrm) / facing
            p = ro + rd * np.where(np.isfinite(t), t, 0.0)[:, None]
            inside = (facing < -1e-3) & (t > 0) & (np.linalg.norm(p - centre, axis=1) <= rho)
            zb = depth[y0:y1, x0:x1].reshape(-1)
            win = inside & (t < zb)
            zb[win] = t[win]
            depth[y0:y1, x0:x1] = zb.reshape(y1 - y0, x1 - x0)
            ib = ids[y0:y1, x0:x1].reshape(-1)
            ib[win] = MARKER_ID0 + k
            ids[y0:y1, x0:x1] = ib.reshape(y1 - y0, x1 - x0)
            nb = normal[y0:y1, x0:x1].reshape(-1, 3)
            nb[win] = nrm
            normal[y0:y1, x0:x1] = nb.reshape(y1 - y0, x1 - x0, 3)

    # Shading: albedo × (ambient + diffuse), background where nothing was hit.
    if light is None:
        light = -camera.axis + 0.6 * camera.R[1] * -1.0  # from the camera, a little above
    light = np.asarray(light, float)
    light = light / np.linalg.norm(light)
    table = np.zeros((len(geom.cap_r) + len(MARKER_NAMES), 3))
    for i, part in enumerate(geom.cap_part):
        if isinstance(albedo, Mapping):
            prefix = part.split("_")[0]
            table[i] = albedo.get(part, albedo.get(prefix, albedo.get("*", (128, 128, 128))))
        else:
            table[i] = albedo
    for k, name in enumerate(MARKER_NAMES):
        table[len(geom.cap_r) + k] = COLOURS[MARKERS[name]]
    lookup = np.where(ids >= MARKER_ID0, ids - MARKER_ID0 + len(geom.cap_r), ids)
    hit = ids >= 0
    lambert = np.clip(normal @ light, 0.0, 1.0)
    shade = ambient + (1.0 - ambient) * lambert
    if isinstance(background, np.ndarray) and background.ndim == 3:
        image = background.astype(np.float32, copy=True)
    else:
        image = np.empty((h, w, 3), np.float32)
        image[:] = np.asarray(background, np.float32)
    image[hit] = (table[lookup[hit]] * shade[hit][:, None]).astype(np.float32)
    return Render(image=image, ids=ids, depth=depth)


#: The prompt's look: a thin blue-grey skeleton with the markers, on a light background.
PROMPT_BONE = (190, 160, 120)
PROMPT_BACKGROUND = (242, 242, 242)
PROMPT_RADIUS_SCALE = 0.6


def render_prompt(
    angles: Mapping[str, float] | np.ndarray,
    view: str,
    *,
    hand: str = "right",
    width: int = 640,
    height: int = 480,
    hand_length: float = 185.0,
    markers: bool = True,
) -> np.ndarray:
    """The target posture ``angles`` (radians) as a skeleton of linked cylinders, BGR uint8."""
    from handeyed.hand import angles_vector
    from handeyed.vision.layout import hand_geometry
    from handeyed.vision.views import camera_for

    geom = hand_geometry(angles, hand_length=hand_length, side=hand,
                         radius_scale=PROMPT_RADIUS_SCALE)  # fmt: skip
    cam = camera_for(view, hand_side=hand, hand_length=hand_length, width=width, height=height,
                     prompt=angles_vector(angles))  # fmt: skip
    out = render_geometry(geom, cam, albedo=PROMPT_BONE, background=PROMPT_BACKGROUND,
                          ambient=0.45, markers=markers, marker_radius=0.013)  # fmt: skip
    return np.clip(out.image, 0, 255).astype(np.uint8)


def render_animation(
    target_at: Callable[[float], np.ndarray], duration_s: float, view: str, *,
    fps: float = 10.0, hand: str = "right", width: int = 640, height: int = 480,
) -> list[np.ndarray]:  # fmt: skip
    """The animated prompt of a guided motion: :func:`render_prompt` of ``target_at(t)``
    (radians, ``t`` seconds into the motion) at ``fps`` frames a second over ``duration_s``."""
    times = np.arange(0.0, duration_s + 1e-9, 1.0 / fps)
    return [render_prompt(target_at(float(t)), view, hand=hand, width=width, height=height)
            for t in times]  # fmt: skip


def render_live(
    frame: np.ndarray,
    angles: Mapping[str, float] | np.ndarray,
    view: str,
    *,
    hand: str = "right",
) -> np.ndarray:
    """The skeleton at ``angles`` (radians) beside the video ``frame``: one BGR image."""
    if frame.ndim != 3 or frame.shape[2] != 3 or frame.size == 0:
        raise VisionError(f"live view needs an H×W×3 frame, got shape {frame.shape}")
    h, w = frame.shape[:2]
    skeleton = render_prompt(angles, view, hand=hand, width=w, height=h, markers=False)
    return np.hstack([frame.astype(np.uint8, copy=False), skeleton])


def save_png(path: str | Path, image: np.ndarray) -> Path:
    """Write ``image`` (BGR uint8) as a PNG file; ``VisionError`` names the file on failure."""
    import cv2

    path = Path(path)
    try:
        ok = cv2.imwrite(str(path), image)
    except cv2.error as err:
        raise VisionError(f"{path}: cannot write PNG: {err}") from err
    if not ok:
        raise VisionError(f"{path}: cannot write PNG (bad folder or extension?)")
    return path


def encode_png(image: np.ndarray) -> bytes:
    """``image`` (BGR uint8) as PNG bytes (for durable session captures)."""
    import cv2

    ok, buf = cv2.imencode(".png", image)
    if not ok:
        raise VisionError(f"cannot encode a {image.shape} image as PNG")
    return bytes(buf)


def encode_jpeg(image: np.ndarray, quality: int = 80) -> bytes:
    """``image`` (BGR uint8) as JPEG bytes (the console's camera view)."""
    import cv2

    ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise VisionError(f"cannot encode a {image.shape} image as JPEG")
    return bytes(buf)
