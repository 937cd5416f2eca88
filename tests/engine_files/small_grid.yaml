name: small_grid
description: A small version of the calibration protocol (engine tests).
parameters:
  fovs: {type: list, default: [1, 2, 3]}
  half_width_deg: {type: float, default: 1.0}
  step_deg: {type: float, default: 0.5}
  frames: {type: int, default: 3, min: 1}
  settle_s: {type: float, default: 0.5, min: 0}
  test_every: {type: int, default: 5, min: 0}
  result: {type: str, default: result.json}
steps:
  - light: {on: true, level: 1.0}
  - loop:
      over: fovs
      as: fov
      steps:
        - select_fov: {fov: "${fov}"}
        - grid: {half_width_deg: "${half_width_deg}", step_deg: "${step_deg}", frames: "${frames}",
                 settle_s: "${settle_s}", test_every: "${test_every}"}
        - checkpoint: {label: "FOV ${fov} done"}
  - light: {on: false}
  - analysis: {name: mean_spots, json: "${result}"}
  - report: {title: small grid}
