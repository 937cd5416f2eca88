name: track_only
parameters:
  outer_max: {type: float, default: 5.0}
steps:
  - light: {on: true}
  - track:
      points: [{outer: 0, middle: 0, inner: 0}, {outer: "${outer_max}", middle: 1, inner: 90}, {outer: -2, middle: 2, inner: 0}]
      do: [{settle: {seconds: 1.5}}]
  - checkpoint: {}
