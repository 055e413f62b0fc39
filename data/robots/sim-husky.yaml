# The simulated Husky of robot/sim: three 224x224 wide-angle (100 deg) cameras, left/front/right,
# 0.5 m above base_link and tilted 10 deg down, RTK-grade GPS, IMU, wheel odometry.
name: sim-husky
base_frame: base_link
topics:
  gps: /gps/fix
  imu: /imu/data
  odom: /odom
  cmd: /cmd_vel
cameras:
  left:
    topic: /cam_left/image/compressed
    info_topic: /cam_left/camera_info
    intrinsics: {width: 224, height: 224, fx: 93.97916, fy: 93.97916, cx: 111.5, cy: 111.5,
                 distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.0, 0.25, 0.5], ypr_deg: [90, 10, 0]}
  front:
    topic: /cam_front/image/compressed
    info_topic: /cam_front/camera_info
    intrinsics: {width: 224, height: 224, fx: 93.97916, fy: 93.97916, cx: 111.5, cy: 111.5,
                 distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.2985, 0.0, 0.5], ypr_deg: [0, 10, 0]}
  right:
    topic: /cam_right/image/compressed
    info_topic: /cam_right/camera_info
    intrinsics: {width: 224, height: 224, fx: 93.97916, fy: 93.97916, cx: 111.5, cy: 111.5,
                 distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.0, -0.25, 0.5], ypr_deg: [-90, 10, 0]}
gps_antenna_m: [0.0, 0.0, 0.8]
map: {node_spacing_m: 1.0, neighbour_radius_m: 3.0, image_tolerance_s: 0.1}
frontiers: {cell_size_m: 2.0, zone_cells: 10}
limits: {v_min_mps: 0.0, v_max_mps: 1.0, omega_min_radps: -1.0, omega_max_radps: 1.0}
control_hz: 5
