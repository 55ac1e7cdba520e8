"""The event-camera model (DESIGN §5): photoreceptor, thresholds with mismatch, refractory, leak, shot noise,
arbiter; counter-based random streams."""

from ._camera import EventCamera, event_block_reference, philox, shot_noise_rate_hz
from ._settings import EventCameraSettings

__all__ = ["EventCamera", "EventCameraSettings", "event_block_reference", "philox", "shot_noise_rate_hz"]
