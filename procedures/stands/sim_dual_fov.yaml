name: sim_dual_fov
description: >
  The paper's dual-FOV prototype (Xiong et al. 2019, section 4; docs/conventions.md §9): 2048 x 2048
  pixels of 5.52 um, design focal length 64.4 mm, boresights 180 deg apart in azimuth and 50 deg from
  the zenith. Intrinsics of the truth from Table 2; structure angles near yaw 0 / 180, pitch -50, the
  star near the zenith and the install error are chosen (Table 2 does not give them).
devices:
  turntable:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
        middle: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
        inner: {min_deg: -360, max_deg: 360, max_rate_deg_s: 30, max_accel_deg_s2: 60, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
  star:
    kind: light_source
    plugin: sim
  sensor:
    kind: star_sensor
    plugin: sim_multifov
    settings:
      builtin: dual
      pixel_pitch_mm: 0.00552
      exposure_s: 0.1
      mounted_on: turntable
      illuminated_by: star
      centroid_sigma_px: 0.05
      truth:
        alpha_deg: -41.0
        beta_deg: 89.8
        phi_x_deg: -0.07
        phi_y_deg: 0.11
        phi_z_deg: -0.21
        fovs:
          - {id: 1, f_mm: 64.5426, x0_px: 994.3, y0_px: 1001.1, q1: -8.5684e-6, q2: 1.0074e-7, p1: -4.0130e-5, p2: 1.6225e-5, yaw_deg: 0.13, pitch_deg: -50.08, roll_deg: 0.06}
          - {id: 2, f_mm: 64.5156, x0_px: 1004.9, y0_px: 1008.0, q1: -1.2138e-5, q2: 1.0914e-7, p1: -2.1434e-5, p2: 2.8171e-5, yaw_deg: 179.91, pitch_deg: -49.94, roll_deg: -0.11}
safety:
  turntable:
    outer: {min_deg: -70, max_deg: 70, max_rate_deg_s: 20}
    middle: {min_deg: -70, max_deg: 70, max_rate_deg_s: 20}
    inner: {min_deg: -200, max_deg: 200, max_rate_deg_s: 30}
nominal:
  multifov:
    sensor:
      pixel_pitch_mm: 0.00552
      image_size_px: [2048, 2048]
      fovs:
        - {id: 1, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 0, pitch_deg: -50, roll_deg: 0}
        - {id: 2, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 180, pitch_deg: -50, roll_deg: 0}
    turntable:
      axes: {outer: [1, 0, 0], middle: [0, 1, 0], inner: [0, 0, 1]}
    star_simulator: {alpha_deg: 0, beta_deg: 90}
    centroid_sigma_px: 0.05
