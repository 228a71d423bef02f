name: open_to_fist
description: All four fingers and the thumb close from an open hand into a fist and open again (grasp synergies).
fps: 30
loop: true
keyframes:
  - {t: 0.0, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 0.4, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 1.6, grasp: {pip: 100, thumb_cm: 75}}
  - {t: 2.2, grasp: {pip: 100, thumb_cm: 75}}
  - {t: 3.4, grasp: {pip: 0, thumb_cm: 10}}
