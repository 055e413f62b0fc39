# Clearpath Husky with three OAK-D wide cameras, as in the paper and its reference release
# (intrinsics for 4056x3040 images and camera centres from the release's utils.py).
name: husky-oakd
base_frame: base_link
topics:
  gps: /gps/fix
  imu: /imu/data
  odom: /odometry/filtered
  cmd: /cmd_vel
cameras:
  left:
    topic: /oak_left/color/image/compressed
    info_topic: /oak_left/color/camera_info
    intrinsics: {width: 4056, height: 3040, fx: 2424.06909, fy: 2424.06909, cx: 2020.71301,
                 cy: 1517.57178, distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.0, 0.25, 0.0], ypr_deg: [90, 0, 0]}
  front:
    topic: /oak_front/color/image/compressed
    info_topic: /oak_front/color/camera_info
    intrinsics: {width: 4056, height: 3040, fx: 2413.94434, fy: 2413.94434, cx: 2033.81238,
                 cy: 1516.828, distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.2985, 0.0, 0.0], ypr_deg: [0, 0, 0]}
  right:
    topic: /oak_right/color/image/compressed
    info_topic: /oak_right/color/camera_info
    intrinsics: {width: 4056, height: 3040, fx: 2413.42725, fy: 2413.42725, cx: 2062.99438,
                 cy: 1574.75842, distortion: none, coeffs: []}
    extrinsics: {xyz_m: [0.0, -0.25, 0.0], ypr_deg: [-90, 0, 0]}
gps_antenna_m: [0.0, 0.0, 1.0]
map: {node_spacing_m: 1.0, neighbour_radius_m: 3.0, image_tolerance_s: 0.1}
frontiers: {cell_size_m: 2.0, zone_cells: 10}
limits: {v_min_mps: 0.0, v_max_mps: 1.0, omega_min_radps: -1.0, omega_max_radps: 1.0}
control_hz: 5
