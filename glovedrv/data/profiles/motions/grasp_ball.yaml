name: grasp_ball
description: The hand closes half-way around an imaginary ball (all fingers half bent) and holds it, then opens.
fps: 30
loop: true
keyframes:
  - {t: 0.0, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 1.2, grasp: {pip: [45, 50, 50, 55], thumb_cm: 45, abd: 4}}
  - {t: 2.4, grasp: {pip: [48, 53, 53, 58], thumb_cm: 48, abd: 4}}
  - {t: 3.6, grasp: {pip: 0, thumb_cm: 10}}
