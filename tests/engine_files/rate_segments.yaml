name: rate_segments
description: A rate segment on each axis of the table, capturing at constant rate; one given by time, one by angle.
parameters:
  inner_rate: {type: float, default: 10.0}
  inner_s: {type: float, default: 36.0}
  outer_rate: {type: float, default: 5.0}
  outer_deg: {type: float, default: 40.0}
  start_outer: {type: float, default: -30.0}
steps:
  - move: {outer: "${start_outer}", middle: 0, inner: 0}
  - rate:
      axes: {inner: "${inner_rate}"}
      duration_s: "${inner_s}"
      settle_s: 0.5
      capture: {frames: 4}
  - rate:
      axes: {outer: "${outer_rate}", middle: -2.0}
      angle_deg: "${outer_deg}"
      capture: {frames: 2}
  - rate:
      axes: {middle: 3.0}
      duration_s: 1.0
