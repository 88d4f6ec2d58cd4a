"""Hand-Eye vision: the skeleton renderer, the synthetic camera, and the marker/edge pipeline.

Modules: :mod:`~handeyed.vision.camera` (pinhole model), :mod:`~handeyed.vision.views` (the
camera poses a calibration pose asks for), :mod:`~handeyed.vision.layout` (markers and
capsules of the posed hand), :mod:`~handeyed.vision.render` (the one renderer: prompts,
synthetic camera, live view), :mod:`~handeyed.vision.synthetic` (the synthetic camera),
:mod:`~handeyed.vision.sources` (OpenCV capture, image folder, synthetic), and the pipeline:
:mod:`~handeyed.vision.markers` (colour filtering, §6.2), :mod:`~handeyed.vision.edges` (LoG,
§6.3), :mod:`~handeyed.vision.links` (curled links from their parallel outline edges, §6.3),
:mod:`~handeyed.vision.features` (angles, palm arch and lengths, §6.4),
:mod:`~handeyed.vision.thumb_tm` (thumb TM angles from two views) and
:mod:`~handeyed.vision.pipeline` (``measure(image, view) -> VisionResult``).

OpenCV is imported lazily inside functions, so importing this package does not load it.
"""

from handeyed.errors import VisionError
from handeyed.vision.result import Marker, VisionResult

__all__ = ["Marker", "VisionResult", "require_vision"]


def require_vision() -> None:
    """Raise :class:`VisionError` with the install hint when OpenCV or SciPy is missing."""
    import importlib.util

    missing = [m for m in ("cv2", "scipy") if importlib.util.find_spec(m) is None]
    if missing:
        raise VisionError(
            f"calibration and rendering need the vision extra ({', '.join(missing)} missing): "
            "pip install 'handeyed[vision]'"
        )
