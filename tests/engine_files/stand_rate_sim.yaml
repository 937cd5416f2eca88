name: sim_rate_table
description: Simulated rate table (three axes) with the in-test pinhole star sensor as the sensor captured during rate segments.
devices:
  turntable:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {min_deg: -90, max_deg: 90, max_rate_deg_s: 15, max_accel_deg_s2: 50, settle_s: 0.2}
        middle: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.2}
        inner: {min_deg: -360, max_deg: 360, max_rate_deg_s: 25, max_accel_deg_s2: 60, settle_s: 0.2}
  sensor:
    kind: star_sensor
    plugin: fake_star
    settings:
      mounted_on: turntable
      fovs:
        - {id: 1, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 0, pitch_deg: -30, roll_deg: 0}
safety:
  turntable:
    outer: {min_deg: -45, max_deg: 45, max_rate_deg_s: 15}
    middle: {min_deg: -45, max_deg: 45}
    inner: {continuous: true, max_rate_deg_s: 25}
