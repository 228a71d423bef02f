name: hand_away
description: A half-curled hand moves out of the view to the side, stays away for about a second and comes back (hand lost / hand back).
fps: 30
loop: true
keyframes:
  - t: 0.0
    grasp: {pip: 45, thumb_cm: 40}
    wrist: {position_mm: [0, 0, 350], rotation_deg: [0, 0, 0]}
  - {t: 0.5, wrist: {position_mm: [0, 0, 350]}}
  - {t: 0.9, wrist: {position_mm: [700, 0, 350]}}
  - {t: 2.0, wrist: {position_mm: [700, 0, 350]}}
  - {t: 2.4, wrist: {position_mm: [0, 0, 350]}}
  - {t: 3.0, wrist: {position_mm: [0, 0, 350]}}
