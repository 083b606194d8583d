%YAML:1.0
---
# Demo camera for the rendered cell: 1280×720, f = 1000 px, moderate barrel distortion.
image_width: 1280
image_height: 720
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1000., 0., 640., 0., 1000., 360., 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 5
   cols: 1
   dt: d
   data: [ -0.12, 0.05, 0.0005, -0.0003, 0. ]
