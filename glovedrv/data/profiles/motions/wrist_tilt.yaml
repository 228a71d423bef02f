name: wrist_tilt
description: A relaxed open hand sweeps pitch, then roll, then yaw (+-35 deg each) and a little in depth.
fps: 30
loop: true
keyframes:
  - t: 0.0
    grasp: {pip: 10, thumb_cm: 15}
    wrist: {position_mm: [0, 0, 350], rotation_deg: [0, 0, 0]}
  - {t: 1.0, wrist: {rotation_deg: [0, 35, 0]}}
  - {t: 2.0, wrist: {rotation_deg: [0, -35, 0]}}
  - {t: 3.0, wrist: {rotation_deg: [0, 0, 0]}}
  - {t: 4.0, wrist: {rotation_deg: [35, 0, 0]}}
  - {t: 5.0, wrist: {rotation_deg: [-35, 0, 0]}}
  - {t: 6.0, wrist: {rotation_deg: [0, 0, 0]}}
  - {t: 7.0, wrist: {rotation_deg: [0, 0, 35], position_mm: [20, 10, 420]}}
  - {t: 8.0, wrist: {rotation_deg: [0, 0, -35], position_mm: [-20, -10, 300]}}
  - {t: 9.0, wrist: {rotation_deg: [0, 0, 0], position_mm: [0, 0, 350]}}
