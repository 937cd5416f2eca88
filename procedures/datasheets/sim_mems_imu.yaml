name: sim_mems_imu
product: the simulated MEMS-grade IMU of procedures/stands/sim_imu.yaml (imu/sim_imu, docs/imu.md), calibrated on the rate table
source: >
  metrostand's example data sheet: the figures are this project's choice for the simulated IMU (white noise
  0.005 m/s² and 2e-4 rad/s a sample at 200 Hz), a few times what an IMU that matches its calibration shows on
  the acceptance run (docs/verdicts.md), not a vendor's specification
limits:
  # guard_band U: each value's acceptance zone is its tolerance zone narrowed by that value's own expanded uncertainty
  # U = 2u (the acceptance fit's covariance; ILAC-G8 4.2.2 with w = U, docs/verdicts.md)
  acc_bias_residual_mg: {max_abs: 0.1, unit: mg, guard_band: U, decision_rule: guarded_acceptance, description: accelerometer bias repeatability after calibration}
  gyr_bias_residual_deg_h: {max_abs: 3.0, unit: deg/h, guard_band: U, decision_rule: guarded_acceptance, description: gyro bias repeatability after calibration}
  acc_scale_residual_ppm: {max_abs: 200, unit: ppm, guard_band: U, decision_rule: guarded_acceptance, description: accelerometer scale-factor repeatability}
  gyr_scale_residual_ppm: {max_abs: 100, unit: ppm, guard_band: U, decision_rule: guarded_acceptance, description: gyro scale-factor repeatability}
  acc_misalignment_residual_mrad: {max_abs: 0.2, unit: mrad, guard_band: U, decision_rule: guarded_acceptance, description: accelerometer axis misalignment stability}
  gyr_misalignment_residual_mrad: {max_abs: 0.2, unit: mrad, guard_band: U, decision_rule: guarded_acceptance, description: gyro axis misalignment stability}
  # simple acceptance: the noise densities' U (Allan's sigma of N) is shown, not used (docs/verdicts.md)
  acc_noise_density_m_s_rh: {max: 0.03, unit: m/s/√h, description: velocity random walk}
  gyr_noise_density_deg_rh: {max: 0.07, unit: deg/√h, description: angle random walk}
