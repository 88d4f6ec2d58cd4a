"""Poses a view shows well: what the tests and the bench score the vision pipeline on."""

from __future__ import annotations

import numpy as np

from handeyed import hand


def well_presented(view: str, rng: np.random.Generator) -> np.ndarray:
    """A random pose (25 angles, radians) that ``view`` shows well.

    Side views: the long fingers flexed alike (MCP 0–50°, PIP 0–60°, DIP 0–40°, each finger
    within ±8° of the others) so none hides behind its neighbour. Back view: fingers nearly
    straight (≤ 20°) and spread anywhere in 70% of their abduction range. Thumb view: thumb MCP
    0–40°, IP 0–45°, TM flexion 0–30°, long fingers nearly straight.
    """
    a = np.zeros(len(hand.JOINT_NAMES))
    idx = hand.JOINT_INDEX
    deg = np.radians
    if view in ("side_radial", "side_ulnar"):
        base = rng.uniform([0, 0, 0], [50, 60, 40])
        for f in hand.LONG_FINGERS:
            mcp, pip, dip = np.clip(base + rng.uniform(-8, 8, 3), 0, None)
            a[idx[f"{f}_mcp"]], a[idx[f"{f}_pip"]], a[idx[f"{f}_dip"]] = deg([mcp, pip, dip])
            a[idx[f"{f}_abd"]] = deg(rng.uniform(-4, 4))
    elif view == "back":
        for f in hand.LONG_FINGERS:
            j = hand.JOINT_BY_NAME[f"{f}_abd"]
            a[idx[f"{f}_abd"]] = rng.uniform(0.7 * j.lower, 0.7 * j.upper)
            a[idx[f"{f}_mcp"]] = deg(rng.uniform(0, 20))
            a[idx[f"{f}_pip"]] = deg(rng.uniform(0, 20))
            a[idx[f"{f}_dip"]] = deg(rng.uniform(0, 15))
        a[idx["thumb_tm_abd"]] = deg(rng.uniform(10, 50))
        a[idx["thumb_tm_flex"]] = deg(rng.uniform(0, 20))
    elif view in ("thumb", "thumb_bent"):
        a[idx["thumb_mcp"]] = deg(rng.uniform(0, 40))
        a[idx["thumb_ip"]] = deg(rng.uniform(0, 45))
        a[idx["thumb_tm_flex"]] = deg(rng.uniform(0, 30))
        a[idx["thumb_tm_abd"]] = deg(rng.uniform(10, 40))
        for f in hand.LONG_FINGERS:
            a[idx[f"{f}_mcp"]] = deg(rng.uniform(0, 15))
    else:
        raise KeyError(f"unknown view {view!r}")
    return hand.clip_to_range(a)
