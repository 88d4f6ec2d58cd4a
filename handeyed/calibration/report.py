"""The fit report: a per-joint text table and a PNG a person can read.

:func:`format_report` lists, per joint, the model kept, its sensors, n, in-sample RMSE and R²,
the cross-validated RMSE of every model tried, then the excluded captures, dead sensors,
fallbacks and DIP ratios. :func:`plot_report` draws one panel per joint: the glove counts of a
single-sensor joint against the measured angle with the fitted curve, or predicted against
measured for multi-sensor models, and the residuals underneath. Drawing uses OpenCV (imported
lazily: only calibration tools need it).
"""

from __future__ import annotations

import math
import os
from typing import Any

import numpy as np

from handeyed.calibration.fit import FitData, FitResult, JointFit
from handeyed.calibration.fit_models import feature_map
from handeyed.errors import CalibrationError
from handeyed.hand import DIP_OF_PIP, JOINT_BY_NAME, JOINT_INDEX, JOINT_NAMES, JointGroup
from handeyed.profile.format import Profile

_COLUMNS = ("linear", "linear2", "ridge", "poly")


def _cv(result: FitResult, joint: str, model: str) -> str:
    fit = result.per_model.get(model, {}).get(joint)
    return f"{fit.cv_rmse_deg:6.2f}" if fit is not None else "     -"


def _fate(joint: str, profile: Profile | None) -> str:
    """What the published stream does with a joint the fit could not label."""
    entry = profile.joints.get(joint) if profile is not None else None
    if entry is not None:
        source = (entry.fit or {}).get("source")
        return f"keeps the map of {source}" if source else "keeps its map"
    if joint in DIP_OF_PIP:
        return f"follows {DIP_OF_PIP[joint]} (DIP/PIP ratio)"
    return "published as 0.0"


def format_report(result: FitResult, profile: Profile | None = None) -> str:
    """A readable fit report: per-joint table, exclusions, dead sensors, notes, DIP ratios.

    ``profile`` is the profile written from ``result`` (e.g. with the generic map kept for the
    joints the session could not label); the report then says what each unfitted joint does.
    Without it, unfitted joints are reported as the bare fit leaves them.
    """
    p = result.profile
    glove = p["glove"]
    lines = [
        f"Calibration fit {p['id']}: subject {p['subject'] or '-'}, glove {glove['model']} "
        f"({glove['hand']}, {len(glove['sensors'])} sensors, {glove['bits']}-bit), "
        f"{result.n_captures} captures, {result.folds}-fold CV",
        "",
        f"{'joint':<14} {'model':<7} {'n':>4} {'RMSE°':>6} {'R²':>6} {'CV°':>6} {'sd°':>5} "
        f"{'noise°':>6} {'dw':>3} | "
        f"{'CV° linear':>10} {'linear2':>7} {'coupled':>7} {'ridge':>6} {'poly':>6} | sensors",
    ]
    lines.append("-" * len(lines[-1]))
    for joint in JOINT_NAMES:
        if joint not in result.chosen:
            continue
        fit = result.fit_of(joint)
        sensors = ", ".join(fit.sensors) if len(fit.sensors) <= 3 else f"{len(fit.sensors)} sensors"
        if fit.model == "ratio":
            sensors = f"{result.dip_ratio[JOINT_BY_NAME[joint].finger]:.3f} × {DIP_OF_PIP[joint]}"
        lines.append(
            f"{joint:<14} {fit.model:<7} {fit.n:>4} {fit.rmse_deg:6.2f} {fit.r2:6.3f} "
            f"{fit.cv_rmse_deg:6.2f} {fit.sd_deg:5.2f} {fit.noise_deg:6.2f} "
            f"{fit.downweighted:>3} | "
            f"{_cv(result, joint, 'linear'):>10} "
            f"{_cv(result, joint, 'linear2'):>7} {_cv(result, joint, 'coupled'):>7} "
            f"{_cv(result, joint, 'ridge'):>6} "
            f"{_cv(result, joint, 'poly'):>6} | {sensors}"
        )
    groups: dict[str, list[float]] = {}
    for joint in result.chosen:
        group = JOINT_BY_NAME[joint].group
        if group is not JointGroup.WRIST and result.fit_of(joint).n:
            groups.setdefault(group.value, []).append(result.fit_of(joint).cv_rmse_deg)
    lines += ["", "CV RMSE by group (RMS over joints): " + ", ".join(
        f"{g} {math.sqrt(np.mean(np.square(v))):.2f}°" for g, v in groups.items()
    )]  # fmt: skip
    sections: list[tuple[str, list[str]]] = [
        ("Excluded captures", [f"#{i}: {why}" for i, why in result.excluded_captures]),
        (
            "Faulty sensors (dead, stuck or not following their joint; left out of every model)",
            [f"{s}: {why}" for s, why in result.dead_sensors],
        ),
        ("Fallbacks", [f"{j}: {note}" for j, note in result.notes.items() if "faulty" in note]),
        (
            "Not fitted",
            [f"{j}: {why}; {_fate(j, profile)}" for j, why in result.unfitted],
        ),
    ]
    for title, items in sections:
        lines += ["", f"{title}: {'none' if not items else len(items)}"]
        lines += [f"  {item}" for item in items]
    lines += [
        "",
        "DIP/PIP ratio: " + ", ".join(f"{f} {r:.3f}" for f, r in result.dip_ratio.items()),
    ]
    return "\n".join(lines) + "\n"


# --- plot ----------------------------------------------------------------------------------------

_W, _H = 330, 270  # one panel, pixels
_COLS = 5
_BG, _INK, _GRID = (255, 255, 255), (40, 40, 40), (225, 225, 225)
_DOT, _FIT, _BAD = (200, 120, 30), (30, 30, 200), (0, 0, 220)  # BGR: blue dots, red line/outliers


def _nice_ticks(lo: float, hi: float, count: int = 4) -> list[float]:
    if not np.isfinite(lo) or not np.isfinite(hi) or hi <= lo:
        return [lo]
    raw = (hi - lo) / count
    mag = 10 ** math.floor(math.log10(raw))
    step = next(m * mag for m in (1, 2, 5, 10) if m * mag >= raw)
    first = math.ceil(lo / step) * step
    return [first + i * step for i in range(int((hi - first) / step) + 1)]


class _Axes:
    """A data rectangle inside a panel image, with ticks and labels."""

    def __init__(self, img: Any, box: tuple[int, int, int, int], xr: tuple[float, float],
                 yr: tuple[float, float]) -> None:  # fmt: skip
        self.img, (self.x0, self.y0, self.x1, self.y1) = img, box
        pad_x = (xr[1] - xr[0]) * 0.05 or 1.0
        pad_y = (yr[1] - yr[0]) * 0.08 or 1.0
        self.xr = (xr[0] - pad_x, xr[1] + pad_x)
        self.yr = (yr[0] - pad_y, yr[1] + pad_y)

    def px(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u = self.x0 + (np.asarray(x) - self.xr[0]) / (self.xr[1] - self.xr[0]) * (self.x1 - self.x0)
        v = self.y1 - (np.asarray(y) - self.yr[0]) / (self.yr[1] - self.yr[0]) * (self.y1 - self.y0)
        return np.round(u).astype(int), np.round(v).astype(int)

    def frame(self, cv2: Any, xlabel: str, ylabel: str, xticks: bool = True) -> None:
        """Grid, tick labels (x only when ``xticks``), box, and the axis labels."""
        font = cv2.FONT_HERSHEY_SIMPLEX
        for t in _nice_ticks(*self.yr):
            _, v = self.px(np.array([0.0]), np.array([t]))
            cv2.line(self.img, (self.x0, int(v[0])), (self.x1, int(v[0])), _GRID, 1)
            cv2.putText(self.img, f"{t:g}", (2, int(v[0]) + 4), font, 0.33, _INK, 1, cv2.LINE_AA)
        for t in _nice_ticks(*self.xr):
            u, _ = self.px(np.array([t]), np.array([0.0]))
            cv2.line(self.img, (int(u[0]), self.y0), (int(u[0]), self.y1), _GRID, 1)
            if xticks:
                cv2.putText(self.img, f"{t:g}", (int(u[0]) - 8, self.y1 + 12), font, 0.33, _INK,
                            1, cv2.LINE_AA)  # fmt: skip
        cv2.rectangle(self.img, (self.x0, self.y0), (self.x1, self.y1), _INK, 1)
        if xlabel:
            cv2.putText(self.img, xlabel, (self.x0 + 4, self.y1 + 25), font, 0.36, _INK, 1,
                        cv2.LINE_AA)  # fmt: skip
        cv2.putText(self.img, ylabel, (self.x0 + 4, self.y0 + 12), font, 0.34, _INK, 1,
                    cv2.LINE_AA)  # fmt: skip

    def dots(self, cv2: Any, x: np.ndarray, y: np.ndarray, colour: tuple[int, int, int]) -> None:
        u, v = self.px(x, y)
        for a, b in zip(u, v, strict=True):
            cv2.circle(self.img, (int(a), int(b)), 2, colour, -1, cv2.LINE_AA)

    def crosses(self, cv2: Any, x: np.ndarray, y: np.ndarray) -> None:
        u, v = self.px(x, np.clip(y, *self.yr))
        for a, b in zip(u, v, strict=True):
            cv2.drawMarker(self.img, (int(a), int(b)), _BAD, cv2.MARKER_TILTED_CROSS, 8, 2)

    def curve(self, cv2: Any, x: np.ndarray, y: np.ndarray, colour: tuple[int, int, int]) -> None:
        u, v = self.px(x, y)
        pts = np.stack([u, v], axis=1).reshape(-1, 1, 2).astype(np.int32)
        cv2.polylines(self.img, [pts], False, colour, 2, cv2.LINE_AA)


def _predict(fit: JointFit, data: FitData, x: np.ndarray | None = None) -> np.ndarray:
    counts = data.counts[:, [data.sensors.index(s) for s in fit.sensors]] if x is None else x
    return fit.intercept + feature_map(counts, fit.features) @ np.asarray(fit.coef)


def _panel(cv2: Any, result: FitResult, data: FitData, joint: str) -> Any:
    img = np.full((_H, _W, 3), _BG, np.uint8)
    fit = result.fit_of(joint)
    j = JOINT_INDEX[joint]
    measured = np.degrees(data.angles[:, j])
    bad = np.zeros(data.n, dtype=bool)
    for capture, name in result.excluded_labels:
        if name == joint:
            bad[capture] = True
    used = np.isfinite(measured) & ~bad
    # what to plot on x: the sensor for one-sensor maps, PIP for a ratio, else the prediction
    if fit.model == "ratio":
        xs = np.degrees(data.angles[:, JOINT_INDEX[DIP_OF_PIP[joint]]])
        xlabel = f"{DIP_OF_PIP[joint]} measured (deg)"
        ratio = result.dip_ratio[JOINT_BY_NAME[joint].finger]
        pred = ratio * xs
    elif len(fit.sensors) == 1:
        xs = data.counts[:, data.sensors.index(fit.sensors[0])]
        xlabel = f"{fit.sensors[0]} (counts)"
        pred = np.degrees(_predict(fit, data))
    else:
        pred = np.degrees(_predict(fit, data))
        xs = pred
        xlabel = "predicted (deg)"
    shown = used & np.isfinite(xs)
    cv2.putText(img, f"{joint}  [{fit.model}]", (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _INK, 1,
                cv2.LINE_AA)  # fmt: skip
    cv2.putText(img, f"n {fit.n}  CV {fit.cv_rmse_deg:.2f} deg  R2 {fit.r2:.3f}", (6, 32),
                cv2.FONT_HERSHEY_SIMPLEX, 0.38, _INK, 1, cv2.LINE_AA)  # fmt: skip
    if not shown.any():
        return img
    finite_x = xs[np.isfinite(xs)]
    yvals = measured[shown]
    main = _Axes(img, (34, 40, _W - 8, 172), (float(finite_x.min()), float(finite_x.max())),
                 (float(yvals.min()), float(yvals.max())))  # fmt: skip
    main.frame(cv2, "", "measured (deg)", xticks=False)
    main.dots(cv2, xs[shown], measured[shown], _DOT)
    if fit.model == "ratio" or len(fit.sensors) != 1:
        line = np.array(main.xr)
        main.curve(cv2, line, line * (ratio if fit.model == "ratio" else 1.0), _FIT)
    else:
        grid = np.linspace(finite_x.min(), finite_x.max(), 60)
        main.curve(cv2, grid, np.degrees(_predict(fit, data, grid[:, None])), _FIT)
    flagged = bad & np.isfinite(measured) & np.isfinite(xs)
    if flagged.any():
        main.crosses(cv2, xs[flagged], measured[flagged])
    resid = measured[shown] - pred[shown]
    span = max(float(np.max(np.abs(resid))), 3.0 * fit.cv_rmse_deg, 0.5)
    low = _Axes(img, (34, 178, _W - 8, _H - 40), main.xr, (-span, span))
    low.xr = main.xr  # share the x scale exactly
    low.frame(cv2, xlabel, "residual (deg)")
    zero = np.array(main.xr)
    low.curve(cv2, zero, np.zeros(2), _GRID)
    low.dots(cv2, xs[shown], resid, _DOT)
    return img


def plot_report(result: FitResult, data: FitData, path: str | os.PathLike[str]) -> None:
    """Write the fit report as a PNG at ``path``: one panel per fitted joint, in a grid.

    Dots are captures, the red curve the fitted map (or the identity for multi-sensor models),
    red crosses the labels excluded as gross; under each panel the residuals (measured − fitted,
    degrees). Raises :class:`CalibrationError` if the file cannot be written.
    """
    import cv2  # lazily: only calibration tools draw

    joints = [j for j in JOINT_NAMES if j in result.chosen and result.fit_of(j).n]
    rows = max(1, math.ceil(len(joints) / _COLS))
    head = 56
    sheet = np.full((head + rows * _H, _COLS * _W, 3), _BG, np.uint8)
    p = result.profile
    title = (f"handeyed fit {p['id']}  subject {p['subject'] or '-'}  glove {p['glove']['model']}"
             f"  {result.n_captures} captures, {result.folds}-fold CV")  # fmt: skip
    cv2.putText(sheet, title, (10, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.65, _INK, 1, cv2.LINE_AA)
    dead = ", ".join(s for s, _ in result.dead_sensors) or "none"
    sub = (f"faulty sensors: {dead}   excluded captures: {len(result.excluded_captures)}   "
           "blue: captures  red: fit  x: excluded label")  # fmt: skip
    cv2.putText(sheet, sub, (10, 46), cv2.FONT_HERSHEY_SIMPLEX, 0.45, _INK, 1, cv2.LINE_AA)
    for k, joint in enumerate(joints):
        r, c = divmod(k, _COLS)
        panel = _panel(cv2, result, data, joint)
        sheet[head + r * _H : head + (r + 1) * _H, c * _W : (c + 1) * _W] = panel
        cv2.rectangle(sheet, (c * _W, head + r * _H), ((c + 1) * _W - 1, head + (r + 1) * _H - 1),
                      _GRID, 1)  # fmt: skip
    try:
        ok = cv2.imwrite(os.fspath(path), sheet)
    except cv2.error as err:
        raise CalibrationError(f"{os.fspath(path)}: cannot write the fit plot: {err}") from err
    if not ok:
        raise CalibrationError(f"{os.fspath(path)}: cannot write the fit plot")
