name: imu_rate
description: >
  Rate test of an IMU on the three-axis table (docs/imu.md): from the zero position, constant rates of
  both signs about each IMU axis (the outer axis turns the IMU about its x axis, the middle about y, the
  inner about z: with the nominal mounting B = P), each reached on a ramp, settled, then recorded during a
  rate segment; then static positions (the six faces, or with positions=positions24 the 24 of the
  multi-position test: the 24-position + rate procedure) so that the accelerometers and the gyro biases
  are determined too, and the IMU calibration (imu_calibration), its data set written to the run's result
  folder.
parameters:
  rates: {type: list, default: [1, -1, 10, -10, 100, -100, 300, -300], description: "rates about each axis (deg/s)"}
  record_s: {type: float, default: 5.0, min: 0.05, description: record per rate (s)}
  settle_s: {type: float, default: 0.5, min: 0, description: at the rate before recording (s)}
  positions: {type: str, default: faces6, description: "static positions after the rates: faces6 or positions24"}
  static_s: {type: float, default: 5.0, min: 0.05, description: record per static position (s)}
  rate_hz: {type: float, default: 200.0, min: 1, follows: sensor.rate_hz, description: "the IMU's sample rate (samples = record_s x rate_hz): the stand's IMU setting rate_hz when it gives one"}
  result: {type: str, default: calibration.json, description: calibration result file}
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
  - imu_positions: {set: "${positions}", samples: "${round(static_s * rate_hz)}", settle_s: "${settle_s}"}
  - move: {outer: 0, middle: 0, inner: 0}
  - analysis: {name: imu_calibration, json: "${result}", args: {dataset: dataset}}
  - report: {title: IMU rate calibration, path: report.md}
