name: demo
description: >-
  A 24-second loop through everything: open hand, fist, scissors, holding a ball, the thumb curling
  behind the palm, fingers moving while hidden, and wrist tilts; the hand drifts a little in the frame.
fps: 30
loop: true
keyframes:
  - t: 0.0
    grasp: {pip: 5, thumb_cm: 10}
    wrist: {position_mm: [0, 10, 360], rotation_deg: [0, 0, 0]}
  - {t: 1.0, grasp: {pip: 5, thumb_cm: 10}}
  - {t: 2.5, grasp: {pip: 100, thumb_cm: 75}, wrist: {position_mm: [10, 0, 340]}}
  - {t: 3.3, grasp: {pip: 100, thumb_cm: 75}}
  - {t: 4.8, grasp: {pip: 5, thumb_cm: 10}, wrist: {position_mm: [0, 10, 360]}}
  - t: 6.2
    angles_deg:
      thumb: {cm_palmar: 70, cm_radial: 25, mp: 45, ip: 60}
      index: {mp_flex: 5, mp_abd: 12, pip: 5, dip: 3}
      middle: {mp_flex: 5, mp_abd: -12, pip: 5, dip: 3}
      ring: {mp_flex: 85, mp_abd: 0, pip: 100, dip: 67}
      little: {mp_flex: 85, mp_abd: 0, pip: 100, dip: 67}
  - {t: 7.2, angles_deg: {index: {mp_abd: 2}, middle: {mp_abd: -2}}}
  - {t: 8.2, angles_deg: {index: {mp_abd: 14}, middle: {mp_abd: -14}}}
  - {t: 9.6, grasp: {pip: [45, 50, 50, 55], thumb_cm: 45, abd: 4}, wrist: {rotation_deg: [0, 15, 0]}}
  - {t: 10.8, grasp: {pip: [48, 53, 53, 58], thumb_cm: 48, abd: 4}, wrist: {rotation_deg: [10, 15, 0]}}
  - {t: 12.0, grasp: {pip: 5, thumb_cm: 5}, wrist: {rotation_deg: [0, 0, 0]}}
  - {t: 13.4, angles_deg: {thumb: {cm_palmar: 90, cm_radial: 40, mp: 60, ip: 80}}}
  - {t: 14.2, angles_deg: {thumb: {cm_palmar: 90, cm_radial: 40, mp: 60, ip: 80}}}
  - {t: 15.4, angles_deg: {thumb: {cm_palmar: 10, cm_radial: 10, mp: 5, ip: 7}}}
  - {t: 16.4, angles_deg: {index: {mp_flex: 85, pip: 95, dip: 63}, middle: {mp_flex: 80, pip: 90, dip: 60}}}
  - {t: 17.2, angles_deg: {index: {mp_flex: 70, pip: 75, dip: 50}, middle: {mp_flex: 90, pip: 100, dip: 67}}}
  - {t: 18.0, angles_deg: {index: {mp_flex: 90, pip: 100, dip: 67}, middle: {mp_flex: 72, pip: 78, dip: 52}}}
  - {t: 19.0, grasp: {pip: 5, thumb_cm: 10}}
  - {t: 20.0, wrist: {rotation_deg: [0, 30, 0]}}
  - {t: 21.0, wrist: {rotation_deg: [25, -20, 0]}}
  - {t: 22.0, wrist: {rotation_deg: [-25, 0, 25], position_mm: [-15, 0, 380]}}
  - {t: 24.0, grasp: {pip: 5, thumb_cm: 10}, wrist: {position_mm: [0, 10, 360], rotation_deg: [0, 0, 0]}}
