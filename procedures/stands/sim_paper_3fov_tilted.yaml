name: sim_paper_3fov_tilted
description: >
  sim_paper_3fov.yaml with one change the calibration in procedures/calibrations/sim_paper_3fov.json does
  not know: the sensor's detectors are tilted against their optical axes (the catalogue effect
  detector_tilt, docs/conventions.md §8: tau_x 3 mrad, tau_y -2 mrad in every FOV), as after a shock that
  moved them. procedures/star_sensor_acceptance.yaml fails on it, naming the measurements that left
  their limits.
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
      builtin: paper3
      exposure_s: 0.1
      mounted_on: turntable
      illuminated_by: star
      centroid_sigma_px: 0.05
      serial: SIM-MFOV-1          # the same unit as sim_paper_3fov's, its detector tilted since its calibration
      effects:                    # hidden: not in the calibration
        - {id: detector_tilt, tau_x: 3.0e-3, tau_y: -2.0e-3}
      truth:                      # Table 1 (FOV3's q2 read as 1.96e-7)
        alpha_deg: 73.2
        beta_deg: 89.7
        phi_x_deg: 0.16
        phi_y_deg: -0.12
        phi_z_deg: 0.17
        fovs:
          - {id: 1, f_mm: 64.43, x0_px: 1014, y0_px: 1005, q1: -1.35e-5, q2: 2.15e-7, p1: 3.85e-5, p2: 1.10e-5, yaw_deg: 0.24, pitch_deg: -29.95, roll_deg: 0.03}
          - {id: 2, f_mm: 64.38, x0_px: 1035, y0_px: 999, q1: -1.56e-5, q2: 2.07e-7, p1: -2.15e-5, p2: 8.84e-6, yaw_deg: 119.86, pitch_deg: -30.13, roll_deg: 0.08}
          - {id: 3, f_mm: 64.51, x0_px: 997, y0_px: 1015, q1: -1.43e-5, q2: 1.96e-7, p1: 9.37e-6, p2: 1.39e-5, yaw_deg: 240.11, pitch_deg: -30.01, roll_deg: -0.17}
safety:
  turntable:
    outer: {min_deg: -60, max_deg: 60, max_rate_deg_s: 20}
    middle: {min_deg: -60, max_deg: 60, max_rate_deg_s: 20}
    inner: {min_deg: -200, max_deg: 200, max_rate_deg_s: 30}
nominal:
  multifov:
    sensor:
      pixel_pitch_mm: 0.0055
      image_size_px: [2048, 2048]
      fovs:                         # design values: 10 deg FOV on 2048 x 5.5 um -> f = 64.4 mm
        - {id: 1, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 0, pitch_deg: -30, roll_deg: 0}
        - {id: 2, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 120, pitch_deg: -30, roll_deg: 0}
        - {id: 3, f_mm: 64.4, x0_px: 1024, y0_px: 1024, yaw_deg: 240, pitch_deg: -30, roll_deg: 0}
    turntable:
      axes: {outer: [1, 0, 0], middle: [0, 1, 0], inner: [0, 0, 1]}
    star_simulator: {alpha_deg: 0, beta_deg: 90}
    centroid_sigma_px: 0.05
