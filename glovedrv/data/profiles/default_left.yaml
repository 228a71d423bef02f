schema_version: 1
kind: hand
name: default_left
hand: left
description: 'Default adult left hand (hand length 187 mm, breadth 84 mm: about the mean of adult men
  and women)'
anthropometry: {hand_length_mm: 187.0, hand_breadth_mm: 84.0, source: 'segment lengths: Buchholz, Armstrong
    & Goldstein 1992, Ergonomics 35(3):261-273 (segment length / hand length); widths and joint placement:
    glovedrv''s fractions of hand breadth (docs/profiles.md)'}
fingers:
  thumb:
    lengths_mm: {metacarpal: 46.94, proximal: 36.65, distal: 29.55}
    radii_mm: {metacarpal: 12.6, proximal: 10.5, distal: 9.66}
    base_mm: [25.2, -21.51, -13.86]
    base_splay_deg: 40.0
  index:
    lengths_mm: {proximal: 45.81, middle: 26.74, distal: 18.14}
    radii_mm: {proximal: 9.66, middle: 8.65, distal: 7.9}
    base_mm: [27.72, 40.77, -12.6]
    base_splay_deg: 4.0
  middle:
    lengths_mm: {proximal: 49.74, middle: 31.79, distal: 20.2}
    radii_mm: {proximal: 9.91, middle: 8.9, distal: 8.06}
    base_mm: [9.24, 42.64, -12.6]
    base_splay_deg: 0.0
  ring:
    lengths_mm: {proximal: 45.63, middle: 30.86, distal: 20.01}
    radii_mm: {proximal: 9.24, middle: 8.32, distal: 7.56}
    base_mm: [-9.24, 37.96, -12.6]
    base_splay_deg: -4.0
  little:
    lengths_mm: {proximal: 38.15, middle: 21.88, distal: 17.58}
    radii_mm: {proximal: 7.98, middle: 7.22, distal: 6.64}
    base_mm: [-26.04, 29.55, -12.6]
    base_splay_deg: -9.0
palm:
  outline_mm:
  - [42.0, 3.74]
  - [39.48, 29.92]
  - [27.72, 43.38]
  - [9.24, 45.81]
  - [-9.24, 42.08]
  - [-27.72, 34.59]
  - [-38.64, 22.44]
  - [-41.16, -9.35]
  - [-36.96, -42.64]
  - [36.96, -42.64]
  thickness_mm: 25.2
  back_z_mm: 0.0
limits_deg:
  thumb:
    cm_palmar: [0.0, 90.0]
    cm_radial: [0.0, 60.0]
    mp: [0.0, 60.0]
    ip: [0.0, 80.0]
  index:
    mp_flex: [0.0, 90.0]
    mp_abd: [-25.0, 25.0]
    pip: [0.0, 100.0]
    dip: [0.0, 80.0]
  middle:
    mp_flex: [0.0, 90.0]
    mp_abd: [-25.0, 25.0]
    pip: [0.0, 100.0]
    dip: [0.0, 80.0]
  ring:
    mp_flex: [0.0, 90.0]
    mp_abd: [-25.0, 25.0]
    pip: [0.0, 100.0]
    dip: [0.0, 80.0]
  little:
    mp_flex: [0.0, 90.0]
    mp_abd: [-25.0, 25.0]
    pip: [0.0, 100.0]
    dip: [0.0, 80.0]
abduction_narrowing: {start_deg: 60.0, slope: 0.5}
synergies:
  dip_per_pip: 0.6666666666666666
  ip_per_mp: 1.3333333333333333
  mp_from_pip: [-0.00012, 0.018, 0.3]
  thumb_mp_from_cm: [0.00018107, -0.024444, 1.4]
  thumb_radial_from_total: [0.0, 0.0, 0.15, 10.0]
  source: placeholders (docs/synergies.md)
markers:
  aruco:
    dictionary: DICT_4X4_50
    id: 1
    side_mm: 30.0
    center_mm: [0.0, 0.0, 0.0]
  tips:
    radius_mm: 7.0
    thumb:
      color_bgr: [255, 0, 255]
      hsv_range: null
    index:
      color_bgr: [0, 200, 0]
      hsv_range: null
    middle:
      color_bgr: [255, 60, 0]
      hsv_range: null
    ring:
      color_bgr: [255, 255, 0]
      hsv_range: null
    little:
      color_bgr: [0, 230, 255]
      hsv_range: null
skin:
  color_bgr: [120, 150, 205]
tables: null
