name: imu_multiposition
description: >
  Multi-position test of an IMU on the three-axis table (docs/imu.md): the 24 orientations of a cube with
  its faces along the table's axes (set positions24), or one per face up (faces6), each reached with the
  three axes, settled, then recorded. Then the IMU calibration (imu_calibration): the accelerometers' 12
  parameters and the gyro biases (static positions show the gyros no rate: their scales and misalignments
  are held at nominal), its data set written to the run's result folder.
parameters:
  set: {type: str, default: positions24, description: "positions24 or faces6"}
  record_s: {type: float, default: 10.0, min: 0.05, description: record per position (s)}
  settle_s: {type: float, default: 1.0, min: 0, description: rest after each move before recording (s)}
  rate_hz: {type: float, default: 200.0, min: 1, follows: sensor.rate_hz, description: "the IMU's sample rate (samples = record_s x rate_hz): the stand's IMU setting rate_hz when it gives one"}
  result: {type: str, default: calibration.json, description: calibration result file}
steps:
  - imu_positions: {set: "${set}", samples: "${round(record_s * rate_hz)}", settle_s: "${settle_s}"}
  - move: {outer: 0, middle: 0, inner: 0}
  - analysis: {name: imu_calibration, json: "${result}", args: {dataset: dataset}}
  - report: {title: IMU multi-position calibration, path: report.md}
