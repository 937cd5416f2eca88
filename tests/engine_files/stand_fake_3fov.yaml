name: sim_fake_3fov
description: Simulated stand with the in-test pinhole star sensor (engine tests).
devices:
  turntable:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.2}
        middle: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.2}
        inner: {min_deg: -360, max_deg: 360, max_rate_deg_s: 30, max_accel_deg_s2: 60, settle_s: 0.2}
  star:
    kind: light_source
    plugin: sim
  sensor:
    kind: star_sensor
    plugin: fake_star
    settings:
      mounted_on: turntable
      illuminated_by: star
      alpha_deg: 0
      beta_deg: 90
      fovs:
        - {id: 1, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 0, pitch_deg: -30, roll_deg: 0}
        - {id: 2, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 120, pitch_deg: -30, roll_deg: 0}
        - {id: 3, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 240, pitch_deg: -30, roll_deg: 0}
safety:
  turntable:
    outer: {min_deg: -45, max_deg: 45}
    middle: {min_deg: -45, max_deg: 45}
nominal:
  multifov:
    sensor:
      pixel_pitch_mm: 0.0055
      image_size_px: [2048, 2048]
      fovs:
        - {id: 1, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 0, pitch_deg: -30, roll_deg: 0}
        - {id: 2, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 120, pitch_deg: -30, roll_deg: 0}
        - {id: 3, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 240, pitch_deg: -30, roll_deg: 0}
    turntable:
      axes: {outer: [1, 0, 0], middle: [0, 1, 0], inner: [0, 0, 1]}
    star_simulator: {alpha_deg: 0, beta_deg: 90}
    centroid_sigma_px: 0.05
