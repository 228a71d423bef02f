name: calibration
description: >-
  The calibration capture of `glovedrv setup`: open flat hand, fingers spread and swept sideways, each
  long finger bent slowly on its own and straightened, a fist held, and the hand open again. Tips stay
  in view except in the fist.
fps: 30
loop: false
wrist: {position_mm: [0, 45, 420], rotation_deg: [0, 0, 0]}
keyframes:
  - {t: 0.0, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 1.0, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 1.6, grasp: {pip: 0, thumb_cm: 10, abd: 20}}
  - {t: 2.6, grasp: {pip: 0, thumb_cm: 10, abd: -20}}
  - {t: 3.2, grasp: {pip: 0, thumb_cm: 10, abd: 0}}
  - {t: 4.7, grasp: {pip: [100, 0, 0, 0], thumb_cm: 10}}
  - {t: 5.7, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 7.2, grasp: {pip: [0, 100, 0, 0], thumb_cm: 10}}
  - {t: 8.2, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 9.7, grasp: {pip: [0, 0, 100, 0], thumb_cm: 10}}
  - {t: 10.7, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 12.2, grasp: {pip: [0, 0, 0, 100], thumb_cm: 10}}
  - {t: 13.2, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 14.2, grasp: {pip: 100, thumb_cm: 75}}
  - {t: 15.2, grasp: {pip: 100, thumb_cm: 75}}
  - {t: 16.2, grasp: {pip: 0, thumb_cm: 10}}
  - {t: 17.0, grasp: {pip: 0, thumb_cm: 10}}
