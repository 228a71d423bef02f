name: thumb_curl
description: Fingers stay open while the thumb curls across and behind the palm (its tip hidden) and back.
fps: 30
loop: true
keyframes:
  - t: 0.0
    angles_deg:
      thumb: {cm_palmar: 5, cm_radial: 5, mp: 0}
      index: {mp_flex: 5, pip: 5}
      middle: {mp_flex: 5, pip: 5}
      ring: {mp_flex: 5, pip: 5}
      little: {mp_flex: 5, pip: 5}
  - t: 1.5
    angles_deg:
      thumb: {cm_palmar: 90, cm_radial: 40, mp: 60}
  - t: 2.3
    angles_deg:
      thumb: {cm_palmar: 90, cm_radial: 40, mp: 60}
  - t: 3.8
    angles_deg:
      thumb: {cm_palmar: 5, cm_radial: 5, mp: 0}
