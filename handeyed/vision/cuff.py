"""Finding the cuff's two markers among the blobs the hand's identification left over.

The wrist is what the cuff markers measure, so they are not predicted from the prompt alone: a
person mirroring a wrist bend lags it by tens of degrees, which moves them far past the
identification's gate. Instead every pair of free blobs of their colour is tried against the
markers predicted over a grid of wrist pitch and yaw (:func:`find_cuff`). The markers' place on
the cuff is :func:`handeyed.vision.layout.cuff_markers`; angles are radians, places pixels.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from handeyed import hand as hand_model
from handeyed.vision.layout import CUFF_MARKERS, MARKER_NAMES, MARKERS, cuff_markers

if TYPE_CHECKING:
    from handeyed.vision.identify import ExpectedLayout

#: The search's wrist angles (radians): a coarse grid over a little more than the range of
#: motion, then a fine one about the best coarse angles.
CUFF_COARSE_STEP = float(np.radians(5.0))
CUFF_FINE_STEP = float(np.radians(1.0))
CUFF_MARGIN = float(np.radians(10.0))
#: Cost per radian away from the prompted wrist (pixels): among equally good fits the
#: prompt's wins.
CUFF_PRIOR_PX_PER_RAD = 3.0
#: The cuff markers' indices in :data:`~handeyed.vision.layout.MARKER_NAMES`.
CUFF_INDEX = np.array([MARKER_NAMES.index(n) for n in CUFF_MARKERS])


def _cuff_grid(
    layout: ExpectedLayout, pitch: np.ndarray, yaw: np.ndarray,
    similarity: tuple[np.ndarray, np.ndarray],
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The cuff markers' aligned pixel positions (G×2×2) and whether each faces the camera
    (G×2), for the wrist at each (``pitch``, ``yaw``) pair (G, radians)."""
    pos, normal = cuff_markers(hand_model.forearm_frame(pitch, yaw))
    mirror = np.array([-1.0, 1.0, 1.0]) if layout.hand == "left" else np.ones(3)
    pts = (pos * layout.hand_length * mirror + layout.geometry.points["wrist"]).reshape(-1, 3)
    uv, _ = layout.camera.project(pts)
    to_eye = layout.camera.centre - pts
    outward = np.einsum("ij,ij->i", normal.reshape(-1, 3) * mirror, to_eye)
    facing = outward > 0.05 * np.linalg.norm(to_eye, axis=1)
    aligned = uv @ similarity[0].T + similarity[1]
    return aligned.reshape(-1, 2, 2), facing.reshape(-1, 2)


def find_cuff(
    layout: ExpectedLayout,
    obs: np.ndarray,
    obs_colour: list[str],
    used: set[int],
    similarity: tuple[np.ndarray, np.ndarray],
    gate: float,
    *,
    search: bool = True,
) -> dict[int, tuple[int, float, np.ndarray]]:
    """The cuff markers among the blobs ``obs`` (N×2 px) the hand left (not in ``used``):
    marker index → (blob index, distance px, distances to every free blob of its colour).

    Every ordered pair of free blobs of the cuff's colour is tried as (distal, proximal) at
    wrist pitch and yaw over their range of motion (a coarse grid, then a fine one about its
    best): the markers' predicted places come through the hand's 2-D ``similarity`` (A and
    t, ``uv' = A uv + t``), and the cost is how far the pair's offset is from the predicted
    one (which a misjudged hand position or scale barely moves), plus a quarter of the distal
    marker's distance from its place, plus :data:`CUFF_PRIOR_PX_PER_RAD` per radian from the
    prompt. The best pair is the cuff when its offset is within ``gate`` and its place within
    three gates (a marker facing away from the camera costs a gate). Without such a pair (one
    cuff marker in the picture, as the fingers' back view sees it), or with ``search`` off (a
    view that does not measure the wrist), a marker predicted in sight takes the nearest free
    blob within ``gate`` of its prompted place."""
    colour = MARKERS[CUFF_MARKERS[0]]
    free = np.array([i for i, c in enumerate(obs_colour) if c == colour and i not in used], int)
    if len(free) < 2 or not search:
        return _cuff_at_prompt(layout, obs, free, similarity, gate)
    n = len(free)
    first, second = np.array([(i, j) for i in range(n) for j in range(n) if i != j]).T
    pts = obs[free]
    offset_obs = pts[second] - pts[first]  # (pairs, 2)
    p0 = float(layout.prompt[hand_model.JOINT_INDEX["wrist_pitch"]])
    y0 = float(layout.prompt[hand_model.JOINT_INDEX["wrist_yaw"]])

    def cost(pitch: np.ndarray, yaw: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        uv, facing = _cuff_grid(layout, pitch, yaw, similarity)  # (G, 2, 2), (G, 2)
        shape = uv[:, 1] - uv[:, 0]
        miss = np.linalg.norm(offset_obs[None] - shape[:, None], axis=2)  # (G, pairs)
        place = np.linalg.norm(pts[first][None] - uv[:, None, 0], axis=2)
        away = gate * (~facing).sum(axis=1)
        prior = CUFF_PRIOR_PX_PER_RAD * np.hypot(pitch - p0, yaw - y0)
        return miss + 0.25 * place + (away + prior)[:, None], miss, place

    def grid(lo: tuple[float, float], hi: tuple[float, float],
             step: float) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
        pp, yy = np.meshgrid(np.arange(lo[0], hi[0] + 1e-9, step),
                             np.arange(lo[1], hi[1] + 1e-9, step), indexing="ij")  # fmt: skip
        return pp.ravel(), yy.ravel()

    jp, jy = hand_model.JOINT_BY_NAME["wrist_pitch"], hand_model.JOINT_BY_NAME["wrist_yaw"]
    m = CUFF_MARGIN
    pitch, yaw = grid((jp.lower - m, jy.lower - m), (jp.upper + m, jy.upper + m), CUFF_COARSE_STEP)
    c, _, _ = cost(pitch, yaw)
    g = np.unravel_index(int(np.argmin(c)), c.shape)[0]
    h = CUFF_COARSE_STEP
    pitch, yaw = grid((pitch[g] - h, yaw[g] - h), (pitch[g] + h, yaw[g] + h), CUFF_FINE_STEP)
    c, miss, place = cost(pitch, yaw)
    g, k = np.unravel_index(int(np.argmin(c)), c.shape)
    if miss[g, k] > gate or place[g, k] > 3.0 * gate:
        return _cuff_at_prompt(layout, obs, free, similarity, gate)
    uv, _ = _cuff_grid(layout, pitch[g : g + 1], yaw[g : g + 1], similarity)
    picked = (first[k], second[k])
    shift = (pts[first[k]] + pts[second[k]] - uv[0, 0] - uv[0, 1]) / 2.0  # the hand misplaced
    out: dict[int, tuple[int, float, np.ndarray]] = {}
    for slot, marker in enumerate(CUFF_INDEX):
        row = np.linalg.norm(pts - (uv[0, slot] + shift), axis=1)
        out[int(marker)] = (int(free[picked[slot]]), float(row[picked[slot]]), row)
    return out


def _cuff_at_prompt(layout: ExpectedLayout, obs: np.ndarray, free: np.ndarray,
                    similarity: tuple[np.ndarray, np.ndarray],
                    gate: float) -> dict[int, tuple[int, float, np.ndarray]]:  # fmt: skip
    """Each cuff marker predicted in sight, on the nearest free blob within ``gate`` of its
    prompted place (see :func:`find_cuff`)."""
    out: dict[int, tuple[int, float, np.ndarray]] = {}
    taken: set[int] = set()
    for marker in CUFF_INDEX:
        if not layout.visible[marker] or len(free) == 0:
            continue
        place = layout.uv[marker] @ similarity[0].T + similarity[1]
        row = np.linalg.norm(obs[free] - place, axis=1)
        i = int(np.argmin(row))
        if row[i] <= gate and i not in taken:
            taken.add(i)
            out[int(marker)] = (int(free[i]), float(row[i]), row)
    return out
