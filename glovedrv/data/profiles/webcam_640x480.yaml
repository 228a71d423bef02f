schema_version: 1
kind: camera
name: webcam_640x480
description: Uncalibrated 640x480 webcam, 60 deg horizontal field of view, no distortion
resolution: [640, 480]
fps: 30.0
intrinsics: {fx: 554.26, fy: 554.26, cx: 319.5, cy: 239.5}
distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
device: null
calibrated: false
