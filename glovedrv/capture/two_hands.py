"""Two hands in one synthetic view (``--source synthetic:two_hands``).

Each hand is rendered by its own :class:`~glovedrv.render.camera.SyntheticCamera` (its profile:
geometry, skin, marker id) playing its own motion; the two images are composited, the nearer
hand (smaller wrist z) over the farther. The frame's ground truth is the first hand's, plus
``truth["hands"]``: every hand's truth by side (``"right"`` / ``"left"``).

``two_hands`` is built in: one motion per side in the built-in motions' ``two_hands/`` folder
(``right.yaml``: right of the image centre; ``left.yaml``: left of it), in opposite phase.
They are not listed as one-hand motions.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np

from glovedrv.pose import Pose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.motion import Motion, builtin_motions_dir, load_motion
from glovedrv.render.options import RenderOptions, RenderResult

TWO_HAND_MOTIONS = ("two_hands",)  # folders of the built-in motions holding right.yaml and left.yaml
_EDGE = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))  # the mask grown over the anti-aliased outline

Hands = HandProfile | tuple[HandProfile, ...]


@dataclasses.dataclass(frozen=True)
class HandsMotion:
    """Several one-hand motions played together (what :class:`SyntheticSource` needs of a Motion)."""

    name: str
    motions: tuple[Motion, ...]

    @property
    def fps(self) -> float:
        return self.motions[0].fps

    @property
    def loop(self) -> bool:
        return all(m.loop for m in self.motions)

    @property
    def duration_s(self) -> float:
        return max(m.duration_s for m in self.motions)

    @property
    def frame_count(self) -> int:
        return max(m.frame_count for m in self.motions)

    def pose_at(self, t_s: float) -> tuple[Pose, ...]:
        return tuple(m.pose_at(t_s) for m in self.motions)


class HandsCamera:
    """Renders one pose per hand profile into one image (nearer hand in front)."""

    def __init__(self, hands: Sequence[HandProfile], camera: CameraProfile, options: RenderOptions) -> None:
        self.cams = [SyntheticCamera(h, camera, options) for h in hands]

    @property
    def image_size(self) -> tuple[int, int]:
        return self.cams[0].image_size

    def render(self, poses: Sequence[Pose], seq: int = 0) -> RenderResult:
        results = [c.render(p, seq) for c, p in zip(self.cams, poses, strict=True)]
        far_first = sorted(range(len(results)), key=lambda i: -poses[i].wrist.position_mm[2])
        img = results[far_first[0]].image.copy()
        mask = results[far_first[0]].mask.copy()
        for i in far_first[1:]:
            r = results[i]
            over = cv2.dilate(r.mask, _EDGE) > 0
            img[over] = r.image[over]
            mask = np.maximum(mask, r.mask)
        truth = dict(results[0].truth)
        truth["hands"] = {r.truth["hand"]: r.truth for r in results}
        return dataclasses.replace(results[0], image=img, mask=mask, truth=truth)


def make_camera(hand: Hands, camera: CameraProfile, options: RenderOptions) -> Any:
    """A SyntheticCamera for one profile, a HandsCamera for a tuple of them."""
    if isinstance(hand, tuple):
        return HandsCamera(hand, camera, options)
    return SyntheticCamera(hand, camera, options)


def hands_for(first: HandProfile, given: Sequence[HandProfile] | None) -> tuple[HandProfile, ...]:
    """The hands a two-hand source shows: ``given`` (the daemon's profiles), else ``first`` and the built-in
    default profile of the other side."""
    if given is not None and len(given) > 1:
        return tuple(given)
    from glovedrv.profile.io import load_hand_profile

    other = "left" if first.hand == "right" else "right"
    return first, load_hand_profile(f"default_{other}")


def side_motion(name: str, side: str, hand: HandProfile | None = None) -> Motion:
    """The ``side`` (right / left) hand's motion of the built-in two-hand motion ``name``."""
    return load_motion(builtin_motions_dir() / name / f"{side}.yaml", hand)


def two_hand_motion(name: str, hands: Sequence[HandProfile]) -> HandsMotion:
    """The built-in two-hand motion ``name`` for ``hands`` (one motion per hand, by side)."""
    return HandsMotion(name, tuple(side_motion(name, h.hand, h) for h in hands))


def dump_hands(hand: Hands) -> Any:
    """JSON-ready form of one profile or a tuple of them (for the render process)."""
    if isinstance(hand, tuple):
        return [h.model_dump(mode="json") for h in hand]
    return hand.model_dump(mode="json")


def load_hands(data: Any) -> Hands:
    """Inverse of :func:`dump_hands`."""
    if isinstance(data, list):
        return tuple(HandProfile.model_validate(d) for d in data)
    return HandProfile.model_validate(data)
