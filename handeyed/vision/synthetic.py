"""The synthetic camera: the gloved hand with its markers, as a 640×480 camera would see it.

The "user" holds each prompted view imperfectly: the hand is turned by a few degrees and
shifted by a few millimetres from the view's nominal pose, and each joint deviates a little from
the prompt. :attr:`Frame.truth` is what the hand actually did (the angles rendered), not the
prompt. On top: glove fabric colour, Lambert shading with a random light, a textured background
free of marker colours, lighting gain, Gaussian sensor noise and a slight blur.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from handeyed import hand as hand_model
from handeyed.records import Frame
from handeyed.vision.intrinsics import NOMINAL, CameraSetup
from handeyed.vision.layout import hand_geometry
from handeyed.vision.render import render_geometry
from handeyed.vision.result import VisionResult
from handeyed.vision.views import camera_for, get_view

#: CyberGlove fabric (dark grey-blue) and the cuff, BGR.
GLOVE_ALBEDO = {"*": (92, 84, 78), "cuff": (70, 66, 64)}


#: Where a fingertip's image moves per radian of joint rotation, pixels (a finger of about 90 mm
#: at about 1.6 px/mm in the nominal views): turns joint speed into motion blur.
BLUR_PX_PER_RAD = 150.0
#: The synthetic camera's glove-to-frame latency is drawn from this range per session (s).
LATENCY_S = (0.030, 0.120)


@dataclass(frozen=True, slots=True)
class CameraTiming:
    """When a video camera exposes its frames and what it says about them.

    Frame ``k`` is exposed for ``exposure_s`` around ``t0 + k / fps``; the host gets it stamped
    ``latency_s`` later than that mid-point (transfer, driver and USB delays: a stamp the host
    cannot correct by itself, so the calibration estimates it from the data); a fraction
    ``drop_rate`` of frames never arrives.
    """

    fps: float = 30.0
    exposure_s: float = 0.012
    latency_s: float = 0.060
    drop_rate: float = 0.02

    def __post_init__(self) -> None:
        if not (1.0 <= self.fps <= 240.0):
            raise ValueError(f"fps must be 1..240, got {self.fps}")
        if not (0.0 < self.exposure_s < 1.0 / self.fps):
            raise ValueError(f"exposure_s must be within one frame period, got {self.exposure_s}")
        if not (0.0 <= self.drop_rate < 0.5):
            raise ValueError(f"drop_rate must be 0..0.5, got {self.drop_rate}")

    @classmethod
    def drawn(cls, seed: int, **kwargs: float) -> CameraTiming:
        """A camera whose latency is drawn from :data:`LATENCY_S` by ``seed`` (the fitter is
        not told it)."""
        rng = np.random.default_rng([int(seed), 0x1A7E])
        return cls(latency_s=float(rng.uniform(*LATENCY_S)), **kwargs)

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.fps)

    def blur_px(self, speed_rad_s: float) -> float:
        """Motion blur (Gaussian σ, pixels) of a hand whose fastest joint turns at
        ``speed_rad_s`` during one exposure: half the smear length."""
        return 0.5 * float(speed_rad_s) * self.exposure_s * BLUR_PX_PER_RAD


def _rotation(axis_angle: np.ndarray) -> np.ndarray:
    theta = float(np.linalg.norm(axis_angle))
    if theta < 1e-12:
        return np.eye(3)
    k = axis_angle / theta
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(theta) * kx + (1 - np.cos(theta)) * kx @ kx


class SyntheticCamera:
    """Renders captures of a synthetic gloved hand with known truth.

    ``seed`` makes every capture sequence reproducible. ``hold_deg`` is the standard deviation
    of the hand's orientation error per axis (degrees), ``hold_mm`` of its position error,
    ``finger_deg`` of each joint's deviation from the prompt; ``noise`` the sensor noise
    (counts, σ) and ``blur`` the optical blur (pixels, σ).
    """

    def __init__(
        self,
        seed: int | None = None,
        width: int = 640,
        height: int = 480,
        *,
        hold_deg: float = 2.5,
        hold_mm: float = 4.0,
        finger_deg: float = 3.0,
        noise: float = 2.5,
        blur: float = 0.7,
    ) -> None:
        self.rng = np.random.default_rng(seed)
        self.width = width
        self.height = height
        self.hold_deg = hold_deg
        self.hold_mm = hold_mm
        self.finger_deg = finger_deg
        self.noise = noise
        self.blur = blur

    def _background(self) -> np.ndarray:
        """A smooth, low-saturation background (no marker colour can appear in it)."""
        import cv2

        rng = self.rng
        base = rng.uniform(150, 200)
        tint = rng.uniform(-12, 12, 3)
        small = rng.normal(0.0, 14.0, (6, 8, 1)).astype(np.float32)
        texture = cv2.resize(small, (self.width, self.height), interpolation=cv2.INTER_CUBIC)
        ramp = np.linspace(-1.0, 1.0, self.width, dtype=np.float32)[None, :] * rng.uniform(-20, 20)
        grey = base + texture.reshape(self.height, self.width) + ramp
        return np.clip(grey[:, :, None] + tint[None, None, :], 0, 255).astype(np.float32)

    def hold(self, prompt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The user's imperfect rendition of ``prompt``: (true angles, 4×4 hand motion, mm)."""
        rng = self.rng
        dev = np.radians(rng.normal(0.0, self.finger_deg, prompt.shape))
        truth = hand_model.clip_to_range(prompt + dev)
        # The paper's DIP follows PIP; the user's fingers keep that loose coupling.
        motion = np.eye(4)
        motion[:3, :3] = _rotation(np.radians(rng.normal(0.0, self.hold_deg, 3)))
        motion[:3, 3] = rng.normal(0.0, self.hold_mm, 3)
        return truth, motion

    def capture(
        self,
        true_angles: np.ndarray,
        view: str,
        hand: str = "right",
        hand_length_mm: float = 185.0,
        t_ns: int | None = None,
        *,
        exact: bool = False,
        setup: CameraSetup = NOMINAL,
        motion_blur_px: float = 0.0,
    ) -> Frame:
        """A frame of the hand asked to hold ``true_angles`` (25, radians) in ``view``.

        The returned :attr:`Frame.truth` is what was rendered (the prompt plus the user's
        deviation); ``exact=True`` renders the prompt exactly, at the nominal hand pose.
        ``setup`` is the camera's lens and distance (its distortion is not rendered);
        ``motion_blur_px`` adds the blur of a hand moving during the exposure (σ, pixels).
        """
        import cv2

        get_view(view)  # KeyError naming the known views
        prompt = hand_model.angles_vector(np.asarray(true_angles, float)).copy()
        if exact:
            truth, motion = prompt.copy(), np.eye(4)
        else:
            truth, motion = self.hold(prompt)
        # The motion is about the hand's centre, not the wrist.
        centre = np.array([0.0, 0.45, 0.0]) * hand_length_mm
        about = np.eye(4)
        about[:3, 3] = centre
        back = np.eye(4)
        back[:3, 3] = -centre
        pose = about @ motion @ back
        cam = camera_for(view, hand_side=hand, hand_length=hand_length_mm, width=self.width,
                         height=self.height, pose=pose, prompt=prompt, setup=setup)  # fmt: skip
        geom = hand_geometry(truth, hand_length=hand_length_mm, side=hand)
        rng = self.rng
        light = -cam.axis + rng.normal(0.0, 0.35, 3) + np.array([0.0, 0.0, 0.4])
        out = render_geometry(geom, cam, albedo=GLOVE_ALBEDO, background=self._background(),
                              light=light, ambient=rng.uniform(0.35, 0.5))  # fmt: skip
        img: np.ndarray = out.image * rng.uniform(0.85, 1.15)
        blur = float(np.hypot(self.blur, motion_blur_px))
        if blur > 0:
            img = cv2.GaussianBlur(img, (0, 0), blur)
        if self.noise > 0:
            img = img + rng.normal(0.0, self.noise, img.shape).astype(np.float32)
        image = np.clip(img + 0.5, 0, 255).astype(np.uint8)
        return Frame(image=image, t_ns=time.time_ns() if t_ns is None else int(t_ns), view=view,
                     hand=hand, truth=truth, prompt=prompt, render=out)  # fmt: skip

    def measure(self, frame: Frame) -> VisionResult:
        """The vision pipeline's :class:`~handeyed.vision.result.VisionResult` for ``frame``."""
        from handeyed.vision.pipeline import measure

        return measure(frame.image, frame.view, hand=frame.hand, prompt=frame.prompt)
