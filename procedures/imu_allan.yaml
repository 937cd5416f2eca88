name: imu_allan
description: >
  Long static record of an IMU for its Allan deviation (IEEE Std 952; docs/imu.md): level at the zero
  position, settled, then one record of record_s seconds (default one hour); its data set is written to
  the run's result folder for `metrostand imu allan DIR/dataset.yaml`.
parameters:
  record_s: {type: float, default: 3600.0, min: 1, description: length of the record (s)}
  settle_s: {type: float, default: 5.0, min: 0, description: rest before recording (s)}
  rate_hz: {type: float, default: 200.0, min: 1, follows: sensor.rate_hz, description: "the IMU's sample rate (samples = record_s x rate_hz): the stand's IMU setting rate_hz when it gives one"}
steps:
  - track:
      points: [{outer: 0, middle: 0, inner: 0}]
      settle_s: "${settle_s}"
      frames: "${round(record_s * rate_hz)}"
  - analysis: {name: imu_allan, json: allan.json, args: {dataset: dataset}}
  - report: {title: IMU Allan deviation, path: report.md}
