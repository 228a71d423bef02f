"""The synthetic camera: a renderer of the hand model with ground truth (docs/renderer.md).

```python
from glovedrv.render import SyntheticCamera, RenderOptions
cam = SyntheticCamera(hand_profile, camera_profile, RenderOptions(seed=1))
res = cam.render(pose, seq=0)          # res.image, res.mask, res.truth
mask = cam.render_silhouette(angles, wrist, size=(320, 240))
```
Motions (keyframed pose sequences) live in :mod:`glovedrv.render.motion`.
"""

from glovedrv.render.camera import SyntheticCamera
from glovedrv.render.options import RenderOptions, RenderResult

__all__ = ["RenderOptions", "RenderResult", "SyntheticCamera"]
