format: glovedrv-tables
format_version: 1
name: default_left
hand_profile: default_left
hand: left
geometry_hash: sha256:809c0c3b6aedb84e345cb1e0db97129f30d9c2e317fc712a98ccb9e8b38ff43a
normalisation: metric
units: {area: mm2, perimeter: mm, total_flexion: pt (0..400), thumb_total: deg, aspect: 1 (height / width)}
kinds:
  total_flexion:
    key_axes: [thumb_total_deg, pitch_deg, roll_deg]
    key_shape: [24, 7, 3]
    value: total_flexion_pt
    tables: 504
    area_cells: 24
    perimeter_cells: 24
  thumb_total:
    key_axes: [aspect, pitch_deg, roll_deg]
    key_shape: [16, 7, 3]
    value: thumb_total_deg
    tables: 336
    area_cells: 24
    perimeter_cells: 24
arrays_sha256: sha256:f5c3975387197fa9bd9e5ec8c69aa64a8fe185774a8d6dac6d3e436c7b67b677
arrays_file: tables-f5c3975387197fa9.npz
generated:
  method: render
  code_version: glovedrv 0.1.0
  poses: 200000
  valid_poses: 198539
  fist_prior_poses: 19912
  seed: 0
  camera: webcam_640x480
  created_utc: '2026-12-14T00:34:17Z'
  seconds: 41.05
  settings:
    poses: 200000
    seed: 0
    size: [320, 240]
    tilt_deg: 30.0
    yaw_deg: 30.0
    distance_mm: [250.0, 500.0]
    offset_frac: 0.05
    independent_frac: 0.1
    finger_spread_deg: 12.0
    abd_sd_deg: 5.0
    synergy_sd_deg: 5.0
    limit_fist_frac: 0.0
    limit_flat_frac: 0.0
    fist_prior_frac: 0.1
    saturation_pip_deg: 80.0
    saturation_quantile: 0.25
    thumb_keys_deg: [0.0, 10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0, 80.0, 90.0, 100.0, 110.0, 120.0, 130.0,
      140.0, 150.0, 160.0, 170.0, 180.0, 190.0, 200.0, 210.0, 220.0, 230.0]
    aspect_step: 0.1
    tilt_keys_deg: [-30.0, -20.0, -10.0, 0.0, 10.0, 20.0, 30.0]
    roll_keys_deg: [-30.0, 0.0, 30.0]
    area_cells: 24
    perimeter_cells: 24
    coverage: [0.5, 99.5]
    cell_statistic: median
