"""The synthetic camera: renders the hand model from the back of the hand, with ground truth.

Skin is drawn by a painter's algorithm over primitives sorted far to near: the
15 finger capsules and the palm prism (its camera-facing face a texture that
carries the ArUco marker). The palm is a slab, so it is ordered by which side of
its camera-facing face a capsule lies on rather than by depth: a finger below
the back of the hand is drawn before the palm and hidden where the palm covers
it. The tip markers are ray-cast per pixel (:mod:`glovedrv.render.occlusion`)
and painted last, only where they are the nearest surface. A label image drawn
with the same primitives (no anti-aliasing) gives the silhouette mask, which
equals the fast path's (:mod:`glovedrv.render.silhouette`).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from glovedrv.joints import FINGERS, angles_to_dict
from glovedrv.kinematics import JOINT_POINT_NAMES, forward
from glovedrv.pose import Pose, WristPose
from glovedrv.profile.models import CameraProfile, HandProfile
from glovedrv.render import aruco as aruco_mod
from glovedrv.render.noise import SensorNoise, apply_sensor, plain_background, texture_background
from glovedrv.render.occlusion import count_in_frame, marker_hits, shade_marker
from glovedrv.render.options import RenderOptions, RenderResult
from glovedrv.render.palm import PalmTexture
from glovedrv.render.scene import (
    MIN_Z_MM,
    SHIFT,
    AnglePrep,
    HandModel,
    Lens,
    ProjectedScene,
    project_scene,
    to_fixed,
    wrist_arrays,
)
from glovedrv.render.silhouette import SilhouettePrims, draw_palm_faces, draw_silhouette, silhouette_prims
from glovedrv.render.skin import capsule_draws, depth_shade, draw_capsule, light_direction

log = logging.getLogger(__name__)

F64 = npt.NDArray[np.float64]
LABEL_SKIN = 1
LABEL_MARKER0 = 10  # marker of finger i has label 10 + i
_SLEEVE_BGR = (72.0, 50.0, 42.0)


def _scaled(bgr: npt.ArrayLike, k: float) -> tuple[float, float, float]:
    c = np.clip(np.asarray(bgr, dtype=float) * k, 0, 255)
    return (float(c[0]), float(c[1]), float(c[2]))


class SyntheticCamera:
    """Renders :class:`~glovedrv.pose.Pose` s of one hand profile through one camera profile."""

    def __init__(self, hand: HandProfile, camera: CameraProfile, options: RenderOptions = RenderOptions()) -> None:
        self.hand = hand
        self.camera = camera
        self.options = options
        self.model = HandModel.from_profile(hand)
        self.prep = AnglePrep(hand)
        self.lens = Lens.from_camera(camera, scale=options.scale)
        self._lenses: dict[tuple[int, int], Lens] = {self.lens.size: self.lens}
        w, h = self.lens.size
        if options.background == "texture":
            self._bg = texture_background(w, h, options.seed)
        else:
            self._bg = plain_background(w, h)
        self._noise = SensorNoise(w, h, options.noise_sigma, options.seed) if options.noise_sigma > 0 else None
        spec = hand.markers.aruco
        aruco_mod.marker_texture(spec)  # validates dictionary and id even when the marker is not drawn
        self._aruco_corners_mm = aruco_mod.square_corners_mm(spec.center_mm, spec.side_mm / 2)
        rest = forward(np.zeros((5, 4)), self.model.geom)
        ppm = float(np.clip(1.6 * self.lens.fx / 350.0, 1.0, 6.0))  # ~1.6 texels per image pixel at 350 mm
        bz, th = self.model.back_z_mm, self.model.thickness_mm
        self._palm_back = PalmTexture(hand, rest, z_mm=bz, back=True, aruco=options.aruco, px_per_mm=ppm)
        self._palm_front = PalmTexture(hand, rest, z_mm=bz - th, back=False, aruco=False, px_per_mm=ppm)
        self._skin = np.asarray(hand.skin.color_bgr, dtype=float)
        self._marker_bgr = [np.asarray(getattr(hand.markers.tips, f).color_bgr, dtype=float) for f in FINGERS]
        self._light_2d = light_direction(options.light_deg)
        self._warned_hand = False

    # ------------------------------------------------------------------ public API

    @property
    def image_size(self) -> tuple[int, int]:
        """(width, height) of full renders."""
        return self.lens.size

    def lens_for(self, size: tuple[int, int] | None) -> Lens:
        """The camera profile's intrinsics scaled to ``size`` = (w, h) (None: the render size)."""
        if size is None:
            return self.lens
        key = (int(size[0]), int(size[1]))
        lens = self._lenses.get(key)
        if lens is None:
            lens = self._lenses[key] = Lens.from_camera(self.camera, size=key)
        return lens

    def rendered_angles(self, angles_deg: npt.ArrayLike) -> F64:
        """What would be rendered for these pose angles: NaN filled (synergies / 0) and clamped."""
        return self.prep(angles_deg)

    def render(self, pose: Pose, seq: int = 0) -> RenderResult:
        """One full frame (shaded hand, markers, background, sensor effects) with its ground truth."""
        if pose.hand != self.hand.hand and not self._warned_hand:
            log.warning("pose says hand=%s but the profile %r is a %s hand; rendering the profile's hand",
                        pose.hand, self.hand.name, self.hand.hand)
            self._warned_hand = True
        opt = self.options
        angles = self.prep(pose.angles_deg)[None]
        rot, pos = wrist_arrays(pose.wrist, 1)
        scene = project_scene(self.model, angles, rot, pos, self.lens)
        prims = silhouette_prims(self.model, scene, opt.markers)
        w, h = self.lens.size
        img = self._bg.copy()
        lab = np.zeros((h, w), np.uint8)
        if opt.sleeve:
            self._draw_sleeve(img, pose.wrist)
        back_view = bool(scene.camera_in_hand_z[0] > self.model.back_z_mm - self.model.thickness_mm / 2)
        behind, front = self._capsule_order(scene, back_view)
        draws = capsule_draws(scene, prims, self._skin, opt.markers, self._light_2d)
        for k in behind:
            if draws[k] is not None:
                draw_capsule(img, lab, draws[k], LABEL_SKIN)
        self._draw_palm(img, lab, scene, prims, back_view)
        for k in front:
            if draws[k] is not None:
                draw_capsule(img, lab, draws[k], LABEL_SKIN)
        vis = self._markers(img, lab, scene, prims, back_view)
        mask = cv2.threshold(lab, 0, 255, cv2.THRESH_BINARY)[1]
        img = apply_sensor(img, brightness=opt.brightness, blur_px=opt.blur_px, noise=self._noise, seq=seq,
                           motion_blur_px=opt.motion_blur_px, motion_blur_deg=opt.motion_blur_deg,
                           jpeg_quality=opt.jpeg_quality)
        return self._result(img, mask, scene, vis, pose.wrist, seq)

    def render_silhouette(self, angles_deg: npt.ArrayLike, wrist: WristPose,
                          size: tuple[int, int] | None = None) -> npt.NDArray[np.uint8]:
        """The hand's mask only (uint8 0/255, (h, w)), intrinsics scaled to ``size`` = (w, h)."""
        a = np.asarray(angles_deg, dtype=float)
        if a.shape != (5, 4):
            raise ValueError(f"angles must have shape (5, 4), got {a.shape}")
        return self.render_silhouettes(a[None], [wrist], size)[0]

    def render_silhouettes(self, angles_deg: npt.ArrayLike, wrists: Sequence[WristPose] | WristPose,
                           size: tuple[int, int] | None = None,
                           out: npt.NDArray[np.uint8] | None = None) -> npt.NDArray[np.uint8]:
        """Masks of N poses: ``angles_deg`` (N, 5, 4), N wrists (or one for all) -> (N, h, w) uint8 0/255.

        FK and projection run once for the whole batch; ``out`` may be a preallocated
        (N, h, w) uint8 array (it is cleared first).
        """
        a = np.asarray(angles_deg, dtype=float)
        if a.ndim != 3 or a.shape[1:] != (5, 4):
            raise ValueError(f"angles must have shape (N, 5, 4), got {a.shape}")
        n = a.shape[0]
        lens = self.lens_for(size)
        rot, pos = wrist_arrays(wrists, n)
        scene = project_scene(self.model, self.prep(a), rot, pos, lens)
        prims = silhouette_prims(self.model, scene, self.options.markers)
        if out is None:
            out = np.zeros((n, lens.height, lens.width), np.uint8)
        else:
            if out.shape != (n, lens.height, lens.width) or out.dtype != np.uint8:
                raise ValueError(f"out must be uint8 of shape {(n, lens.height, lens.width)}")
            out[...] = 0
        for i in range(n):
            draw_silhouette(out[i], prims, i)
        return out

    # ------------------------------------------------------------------ drawing

    def _capsule_order(self, scene: ProjectedScene, back_view: bool) -> tuple[list[int], list[int]]:
        """Capsule indices (finger * 3 + segment) behind and in front of the palm, each far to near."""
        jc, jh = scene.draw_cam_mm[0], scene.joints_hand_mm[0]
        depth = 0.5 * (jc[:, :3, 2] + jc[:, 1:, 2]).reshape(15)
        zmid = 0.5 * (jh[:, :3, 2] + jh[:, 1:, 2]).reshape(15)
        if back_view:
            in_front = zmid > self.model.back_z_mm
        else:
            in_front = zmid < self.model.back_z_mm - self.model.thickness_mm
        order = np.argsort(-depth, kind="stable").tolist()
        return [k for k in order if not in_front[k]], [k for k in order if in_front[k]]

    def _shade(self, z_mm: float, z_ref: float) -> float:
        return float(depth_shade(z_mm, z_ref))

    def _draw_palm(self, img: npt.NDArray[np.uint8], lab: npt.NDArray[np.uint8], scene: ProjectedScene,
                   prims: SilhouettePrims, back_view: bool) -> None:
        hull = prims.palm[0]
        faces = prims.palm_faces[0]
        if hull is None and faces is None:
            return
        z_ref = float(scene.pos_mm[0, 2])
        side_col = _scaled(self._skin, 0.62 * self._shade(float(scene.palm_front_z[0].mean()), z_ref))
        if hull is not None:
            cv2.fillConvexPoly(img, hull, side_col, cv2.LINE_AA, SHIFT)
            cv2.fillConvexPoly(lab, hull, LABEL_SKIN, cv2.LINE_8, SHIFT)
        else:
            draw_palm_faces(img, faces, side_col)  # type: ignore[arg-type]
            draw_palm_faces(lab, faces, LABEL_SKIN)  # type: ignore[arg-type]
        face_px = scene.palm_back_px[0] if back_view else scene.palm_front_px[0]
        face_z = scene.palm_back_z[0] if back_view else scene.palm_front_z[0]
        tex = self._palm_back if back_view else self._palm_front
        tex.draw(img, self.lens, scene.rot[0], scene.pos_mm[0], face_px, self._shade(float(face_z.mean()), z_ref))

    def _draw_sleeve(self, img: npt.NDArray[np.uint8], wrist: WristPose) -> None:
        """A dark sleeve over the forearm, from just below the palm out of the picture (not in the mask)."""
        outline = self.model.palm_back_mm
        y0 = float(outline[:, 1].min())
        half = 0.42 * float(np.ptp(outline[:, 0]))
        zc = self.model.back_z_mm - self.model.thickness_mm / 2
        xc = float(outline[:, 0].mean())
        pts = np.array([[xc - half, y0 + 10, zc], [xc + half, y0 + 10, zc],
                        [xc + 1.25 * half, y0 - 400, zc], [xc - 1.25 * half, y0 - 400, zc]])
        pc = pts @ wrist.rotation_matrix().T + np.asarray(wrist.position_mm)
        if (pc[:, 2] <= MIN_Z_MM).any():
            return
        px = to_fixed(self.lens.project(pc))
        cv2.fillConvexPoly(img, px, _SLEEVE_BGR, cv2.LINE_AA, SHIFT)
        r = int(abs(self.lens.fx * half / pc[0, 2]) * (1 << SHIFT))
        cv2.ellipse(img, ((px[0] + px[1]) // 2).tolist(), (r, max(r // 4, 1)), 0.0, 0, 360, _SLEEVE_BGR, -1,
                    cv2.LINE_AA, SHIFT)

    # ------------------------------------------------------------------ truth

    def _markers(self, img: npt.NDArray[np.uint8], lab: npt.NDArray[np.uint8], scene: ProjectedScene,
                 prims: SilhouettePrims, back_view: bool) -> F64:
        """Ray-cast each tip marker; paint its visible pixels; return visible / unoccluded pixel fractions."""
        out = np.zeros(5)
        for f, hit in enumerate(marker_hits(self.model, scene, prims, self.lens, back_view)):
            if hit is None or hit.total == 0:
                continue
            if self.options.markers:
                seen = shade_marker(img, lab, hit, self._marker_bgr[f], LABEL_MARKER0 + f)
            else:
                seen = count_in_frame(hit, lab.shape)
            out[f] = seen / hit.total
        return out

    def _result(self, img: npt.NDArray[np.uint8], mask: npt.NDArray[np.uint8], scene: ProjectedScene,
                vis: F64, wrist: WristPose, seq: int) -> RenderResult:
        jc = scene.joints_cam_mm[0]
        tips = scene.joints_px[0, :, 3]
        corners_cam = self._aruco_corners_mm @ scene.rot[0].T + scene.pos_mm[0]
        corners = self.lens.project(corners_cam)
        angles = scene.angles_deg[0]
        lens = self.lens
        truth: dict[str, Any] = {
            "angles_deg": angles_to_dict(angles, ndigits=None),
            "wrist": {"position_mm": [float(v) for v in wrist.position_mm],
                      "rotation_deg": [float(v) for v in wrist.rotation_deg]},
            "hand": self.hand.hand,
            "joints_mm": {f: {n: jc[i, k].tolist() for k, n in enumerate(JOINT_POINT_NAMES[f])}
                          for i, f in enumerate(FINGERS)},
            "tips_px": {f: tips[i].tolist() for i, f in enumerate(FINGERS)},
            "tip_visible_fraction": {f: float(vis[i]) for i, f in enumerate(FINGERS)},
            "marker_corners_px": corners.tolist(),
            "marker_id": int(self.hand.markers.aruco.id),
            "hand_pose": {"rotation": scene.rot[0].tolist(), "position_mm": scene.pos_mm[0].tolist()},
            "image_size": [lens.width, lens.height],
            "intrinsics": {"fx": lens.fx, "fy": lens.fy, "cx": lens.cx, "cy": lens.cy},
            "mask_area_px": int(np.count_nonzero(mask)),
            "frame": "",
            "seq": int(seq),
        }
        return RenderResult(img, mask, truth, angles.copy(), jc.copy(), tips.copy(), vis, corners)
