name: hidden_motion
description: >-
  Index and middle curl until their tips hide behind the palm, keep moving while hidden (PIP and MP
  swing between 70 and 100 deg), then come back out. Tests continuation (docs/method.md §5) and shadow space (§6).
fps: 30
keyframes:
  - t: 0.0
    grasp: {pip: 0, thumb_cm: 10}
  - t: 1.0
    angles_deg:
      index: {mp_flex: 85, pip: 95}
      middle: {mp_flex: 80, pip: 90}
  - t: 1.8
    angles_deg:
      index: {mp_flex: 70, pip: 75}
      middle: {mp_flex: 90, pip: 100}
  - t: 2.6
    angles_deg:
      index: {mp_flex: 90, pip: 100}
      middle: {mp_flex: 72, pip: 78}
  - t: 3.4
    angles_deg:
      index: {mp_flex: 75, pip: 80}
      middle: {mp_flex: 88, pip: 98}
  - t: 4.4
    grasp: {pip: 0, thumb_cm: 10}
