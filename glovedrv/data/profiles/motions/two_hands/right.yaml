name: two_hands_right
description: The right hand of synthetic:two_hands (right of the image centre); it closes to a loose fist and opens while the left hand does the opposite.
fps: 30
loop: true
hand: right
keyframes:
  - t: 0.0
    grasp: {pip: 5, thumb_cm: 10}
    wrist: {position_mm: [95, 10, 420], rotation_deg: [0, 0, 0]}
  - {t: 0.5, grasp: {pip: 5, thumb_cm: 10}}
  - {t: 2.0, grasp: {pip: 80, thumb_cm: 60}, wrist: {position_mm: [100, 0, 410]}}
  - {t: 2.5, grasp: {pip: 80, thumb_cm: 60}}
  - {t: 4.0, grasp: {pip: 5, thumb_cm: 10}, wrist: {position_mm: [95, 10, 420]}}
