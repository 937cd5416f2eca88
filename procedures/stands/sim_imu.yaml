name: sim_imu
description: >
  A simulated MEMS-grade IMU (imu/sim_imu, docs/imu.md) at the axes' intersection of a simulated
  three-axis rate table with slip rings (every axis continuous in rate segments, up to 400 deg/s). The
  IMU's hidden truth is a realistic base calibration (scales within 1 %, misalignments of a few mrad,
  biases of a few 10 mg and 0.1 deg/s), white noise at 200 Hz and a small bias instability; no catalogue
  effect is hidden (add one under the IMU's settings: effects).
devices:
  table:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {min_deg: -360, max_deg: 360, max_rate_deg_s: 400, max_accel_deg_s2: 300, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
        middle: {min_deg: -360, max_deg: 360, max_rate_deg_s: 400, max_accel_deg_s2: 300, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
        inner: {min_deg: -360, max_deg: 360, max_rate_deg_s: 400, max_accel_deg_s2: 300, settle_s: 0.2, encoder_resolution_deg: 1.0e-5}
  imu:
    kind: imu
    plugin: sim_imu
    settings:
      mounted_on: table
      serial: SIM-IMU-0001        # the serial it reports (default: SIM-IMU- and a digest of its hidden truth)
      rate_hz: 200
      truth:
        acc.s_x: 1.0042
        acc.s_y: 0.9968
        acc.s_z: 1.0021
        acc.n_xy: 1.2e-3
        acc.n_xz: -0.8e-3
        acc.n_yx: 0.5e-3
        acc.n_yz: 1.6e-3
        acc.n_zx: -1.1e-3
        acc.n_zy: 0.3e-3
        acc.b_x: 0.062
        acc.b_y: -0.041
        acc.b_z: 0.088
        gyr.s_x: 0.9953
        gyr.s_y: 1.0061
        gyr.s_z: 1.0017
        gyr.n_xy: -1.4e-3
        gyr.n_xz: 0.9e-3
        gyr.n_yx: 1.8e-3
        gyr.n_yz: -0.6e-3
        gyr.n_zx: 0.4e-3
        gyr.n_zy: -1.3e-3
        gyr.b_x: 2.1e-3
        gyr.b_y: -1.5e-3
        gyr.b_z: 0.8e-3
      noise:
        acc: {white: 0.005, instability: 2.0e-5, tau_s: 300}
        gyr: {white: 2.0e-4, instability: 1.0e-6, tau_s: 300}
      site: {g_mps2: 9.80665, latitude_deg: 48.0, up_T: [0, 0, 1], north_T: [1, 0, 0]}
safety:
  table:
    outer: {continuous: true, max_rate_deg_s: 400}
    middle: {continuous: true, max_rate_deg_s: 400}
    inner: {continuous: true, max_rate_deg_s: 400}
nominal:
  imu:
    site: {g_mps2: 9.80665, latitude_deg: 48.0, up_T: [0, 0, 1], north_T: [1, 0, 0]}
    turntable:
      axes: {outer: [1, 0, 0], middle: [0, 1, 0], inner: [0, 0, 1]}
    mount_deg: [0, 0, 0]
