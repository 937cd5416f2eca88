name: inclinometer_sweep
description: Bias and scale of an inclinometer from a sweep of the outer axis.
parameters:
  samples: {type: int, default: 50, min: 1}
steps:
  - tilt_sweep: {angles: [-45, -30, -15, 0, 15, 30, 45], samples: "${samples}", settle_s: 0.2, test_every: 3}
  - move: {outer: 0}
  - analysis: {name: inclino_calibration, json: inclino.json, args: {csv: inclino.csv}}
  - report: {title: inclinometer}
