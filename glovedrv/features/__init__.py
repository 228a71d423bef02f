"""The vision front end: frame -> marker pose, visible fingertips, silhouette features.

```python
from glovedrv.features import FrontEnd, silhouette_features, draw_overlay
fe = FrontEnd(hand_profile, camera_profile)          # interfaces.FeatureExtractor
features = fe.extract(frame)                          # glovedrv.types.Features
overlay = draw_overlay(frame.image, features, camera_profile)
```
See docs/frontend.md.
"""

from glovedrv.features.frontend import FrontEnd, FrontEndSettings
from glovedrv.features.overlay import draw_overlay
from glovedrv.features.silhouette import silhouette_features

__all__ = ["FrontEnd", "FrontEndSettings", "draw_overlay", "silhouette_features"]
