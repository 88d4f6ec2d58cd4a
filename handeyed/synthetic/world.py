"""One synthetic world: a synthetic subject's hand, seen by an emulated glove, a synthetic
camera and played by a simulated user, all sharing one truth.

``run --emulate``, ``evaluate``, the bench and the tests build it once and take its parts:

* :attr:`SyntheticWorld.glove`: the emulated glove, on a real pty (``link="pty"``, read through
  the ``serial`` port like real hardware) or in-process (``link="virtual"``, read through the
  ``virtual`` port: no pty, and exact on a virtual-time loop);
* :meth:`SyntheticWorld.port`: the glove source's :class:`~handeyed.glove.ports.Port` to it;
* :meth:`SyntheticWorld.camera`: the synthetic camera filming that hand (needs the vision extra);
  :meth:`SyntheticWorld.video_camera` the same as a 30 fps video camera;
* :meth:`SyntheticWorld.user`: the simulated user who forms the prompted poses on that hand.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from handeyed.clock import Clock
from handeyed.emulator.glove import EmulatedGlove
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.subject import Subject
from handeyed.errors import ConfigError, DeviceInitError
from handeyed.glove.ports import DataCallback, Link, Port
from handeyed.glove.serial_port import SerialPort
from handeyed.synthetic.user import SimulatedUser

if TYPE_CHECKING:
    from handeyed.emulator.virtual import VirtualGlove
    from handeyed.vision.sources import CameraSource

LINKS = ("pty", "virtual")


class SyntheticWorld:
    """A synthetic ``subject`` wearing an emulated ``model`` glove (see the module docstring).

    ``seed`` seeds the motion, the sensor noise, the camera and the simulated user; ``paced``
    false is the emulator's stress mode. Call :meth:`start` (the pty glove serves from then
    on; a virtual glove is made on the event loop when the port is first opened) and
    :meth:`close`.
    """

    def __init__(
        self,
        subject: Subject | None = None,
        *,
        model: str = "cg2-22",
        seed: int | None = None,
        link: str = "pty",
        paced: bool = True,
    ) -> None:
        if link not in LINKS:
            raise ConfigError(f"unknown link {link!r} (known: {', '.join(LINKS)})")
        self.subject = subject if subject is not None else Subject.default()
        self.model = model
        self.seed = int(self.subject.seed if seed is None else seed)
        self.link = link
        self.paced = paced
        self._glove: EmulatedGlove | VirtualGlove | None = None
        self._closed = False

    @classmethod
    def from_file(cls, subject_path: str | None, **kwargs: Any) -> SyntheticWorld:
        """A world of the subject in ``subject_path`` (None: the average subject)."""
        subject = Subject.load(subject_path) if subject_path else Subject.default()
        return cls(subject, **kwargs)

    @property
    def glove(self) -> EmulatedGlove | VirtualGlove:
        if self._glove is None:
            raise ConfigError("the synthetic world's glove is not made yet: start() it first")
        return self._glove

    def _motion(self) -> MotionGenerator:
        return MotionGenerator(self.subject, self.seed)

    def _check_open(self) -> None:
        if self._closed:
            raise DeviceInitError(f"the synthetic world of {self.subject.name} is closed")

    def start(self) -> SyntheticWorld:
        """Start the emulated glove (pty: it serves from now on)."""
        self._check_open()
        if self.link == "pty" and self._glove is None:
            self._glove = EmulatedGlove(self.model, self.subject, motion=self._motion(),
                                        paced=self.paced, seed=self.seed).start()  # fmt: skip
        return self

    def virtual_glove(self) -> VirtualGlove:
        """The in-process glove (``link="virtual"``), made on the running loop at first use."""
        from handeyed.emulator.virtual import VirtualGlove

        self._check_open()
        if self._glove is None:
            self._glove = VirtualGlove(self.model, self.subject, motion=self._motion(),
                                       paced=self.paced, seed=self.seed)  # fmt: skip
        assert isinstance(self._glove, VirtualGlove)
        return self._glove

    def port(self) -> Port:
        """The Port the glove source reads this world's glove through."""
        return _WorldPort(self)

    def camera(self, *, finger_deg: float = 0.0, **kwargs: Any) -> CameraSource:
        """The synthetic camera filming the subject's true hand.

        ``finger_deg`` is the camera's own deviation from the hand (0: glove and camera see one
        hand, as when the simulated user already holds its imperfect pose). Frames are stamped on
        the glove's clock (virtual for a virtual glove on a virtual-time loop).
        """
        from handeyed.vision.sources import SyntheticSource

        return SyntheticSource(
            self.glove.pose_at, seed=self.seed, hand=self.subject.hand,
            hand_length_mm=self.subject.hand_length_mm, finger_deg=finger_deg,
            **{"clock": self.glove.clock, **kwargs},
        )  # fmt: skip

    def video_camera(self, **kwargs: Any) -> CameraSource:
        """The synthetic camera filming the subject's true hand as a 30 fps video camera
        (exposure, motion blur, a latency drawn from the seed, dropped frames; see
        :class:`~handeyed.vision.sources.SyntheticVideoSource`)."""
        from handeyed.vision.sources import SyntheticVideoSource

        return SyntheticVideoSource(
            self.glove.pose_at, seed=self.seed, hand=self.subject.hand,
            hand_length_mm=self.subject.hand_length_mm, **{"clock": self.glove.clock, **kwargs},
        )  # fmt: skip

    def user(self, rng: np.random.Generator | None = None, **kwargs: Any) -> SimulatedUser:
        """The simulated user who forms the prompted poses on the glove's hand."""
        rng = rng if rng is not None else np.random.default_rng(self.seed)
        return SimulatedUser(self.glove, rng, **kwargs)

    def close(self) -> None:
        """Stop the glove (idempotent); the world cannot be started again."""
        self._closed = True
        glove, self._glove = self._glove, None
        if glove is not None:
            glove.close()

    def __enter__(self) -> SyntheticWorld:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()


class _WorldPort(Port):
    """The port of a world's glove, found again at every open: a pty glove gets a new pty
    name when it comes back after :meth:`~EmulatedGlove.disconnect`; a virtual glove is made
    on the loop when first opened."""

    def __init__(self, world: SyntheticWorld) -> None:
        self.world = world
        self.name = f"emulated {world.model} ({world.link})"

    async def open(self, on_data: DataCallback, clock: Clock) -> Link:
        if self.world.link == "pty":
            return await SerialPort(self.world.start().glove.port).open(on_data, clock)
        from handeyed.glove.virtual_port import VirtualPort

        return await VirtualPort(self.world.virtual_glove()).open(on_data, clock)
