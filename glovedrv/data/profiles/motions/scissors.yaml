name: scissors
description: Index and middle stay extended (and open like scissors) while ring, little and thumb curl in.
fps: 30
loop: true
keyframes:
  - t: 0.0
    grasp: {pip: 0, thumb_cm: 10}
  - t: 1.2
    angles_deg:
      thumb: {cm_palmar: 70, cm_radial: 25, mp: 45}
      index: {mp_flex: 5, mp_abd: 8, pip: 5, dip: 3}
      middle: {mp_flex: 5, mp_abd: -8, pip: 5, dip: 3}
      ring: {mp_flex: 85, mp_abd: 0, pip: 100, dip: 67}
      little: {mp_flex: 85, mp_abd: 0, pip: 100, dip: 67}
  - t: 1.8
    angles_deg:
      index: {mp_abd: 15}
      middle: {mp_abd: -15}
  - t: 2.4
    angles_deg:
      index: {mp_abd: 2}
      middle: {mp_abd: -2}
  - t: 3.0
    angles_deg:
      index: {mp_abd: 15}
      middle: {mp_abd: -15}
  - t: 4.2
    grasp: {pip: 0, thumb_cm: 10}
