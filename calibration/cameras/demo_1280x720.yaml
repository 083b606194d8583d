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
# σ of fx, fy, cx, cy (px), k1, k2, p1, p2, k3, as `workcell calibrate camera` writes them (OpenCV's
# stdDeviationsIntrinsics; readers that do not know the key skip it). Measured: 16 rendered chessboard
# views of this camera at 0.05 px RMS (tests/calibration.rs, rendered_chessboard_views_…). A real
# calibration at 0.2–0.3 px RMS states about 5× these.
intrinsics_sigma: !!opencv-matrix
   rows: 1
   cols: 9
   dt: d
   data: [ 0.277, 0.263, 0.418, 0.308, 7.41e-4, 3.36e-3, 7.71e-5, 9.63e-5, 0. ]
