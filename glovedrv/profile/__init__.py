"""Hand and camera profiles: schema, loading with clear errors, atomic writes."""

from glovedrv.profile.io import load_camera_profile, load_hand_profile, save_profile
from glovedrv.profile.models import CameraProfile, HandProfile

__all__ = ["CameraProfile", "HandProfile", "load_camera_profile", "load_hand_profile", "save_profile"]
