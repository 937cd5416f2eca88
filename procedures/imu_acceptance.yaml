name: imu_acceptance
description: >
  Acceptance of a calibrated IMU against its data sheet (docs/verdicts.md): constant rates of both signs about
  each IMU axis (as imu_rate, shorter), the six faces static, then a short static record; the base model
  (docs/imu.md) fitted again to this run and compared with the IMU's imu-calibration/1 file gives the
  biases, scale factors and misalignments left after applying the calibration, the static record the noise
  densities (IEEE 952 N). The calibration file and the data sheet are relative to this file; the default
  calibration is the one `metrostand run procedures/imu_rate.yaml --stand procedures/stands/sim_imu.yaml
  --seed 20261221` wrote.
datasheet: datasheets/sim_mems_imu.yaml
parameters:
  rates: {type: list, default: [100, -100], description: "rates about each axis (deg/s)"}
  record_s: {type: float, default: 2.0, min: 0.05, description: record per rate (s)}
  settle_s: {type: float, default: 0.5, min: 0, description: at the rate or at rest before recording (s)}
  static_s: {type: float, default: 2.0, min: 0.05, description: record per static face (s)}
  noise_s: {type: float, default: 20.0, min: 1, description: the static record of the noise densities (s)}
  rate_hz: {type: float, default: 200.0, min: 1, follows: sensor.rate_hz, description: "the IMU's sample rate (samples = record_s x rate_hz): the stand's IMU setting rate_hz when it gives one"}
  calibration: {type: str, default: calibrations/sim_imu.json, description: "the IMU's imu-calibration/1 file"}
steps:
  - move: {outer: 0, middle: 0, inner: 0}
  - loop:
      over: rates
      as: r
      steps:
        - rate: {axes: {outer: "${r}"}, duration_s: "${record_s}", settle_s: "${settle_s}", capture: {frames: "${round(record_s * rate_hz)}"}}
  - move: {outer: 0, middle: 0, inner: 0}
  - loop:
      over: rates
      as: r
      steps:
        - rate: {axes: {middle: "${r}"}, duration_s: "${record_s}", settle_s: "${settle_s}", capture: {frames: "${round(record_s * rate_hz)}"}}
  - move: {outer: 0, middle: 0, inner: 0}
  - loop:
      over: rates
      as: r
      steps:
        - rate: {axes: {inner: "${r}"}, duration_s: "${record_s}", settle_s: "${settle_s}", capture: {frames: "${round(record_s * rate_hz)}"}}
  - imu_positions: {set: faces6, samples: "${round(static_s * rate_hz)}", settle_s: "${settle_s}"}
  - track:
      points: [{outer: 0, middle: 0, inner: 0}]
      settle_s: "${settle_s}"
      frames: "${round(noise_s * rate_hz)}"
  - analysis: {name: imu_acceptance, json: acceptance.json, args: {calibration: "${calibration}"}}
