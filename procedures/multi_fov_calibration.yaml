name: multi_fov_calibration
description: >
  The paper's protocol (Xiong et al. 2019, section 3; docs/conventions.md §9): the star simulator on,
  then per FOV the inner axis turns the FOV to the star (select_fov) and the outer and middle axes sweep
  a square zig-zag grid of -4..+4 deg in 0.25 deg steps (33 x 33 points) around the FOV's station,
  capturing 30 frames a point after settling; every fifth point of a FOV is a test point (evaluation
  only). Then the multi-FOV calibration of the multifov plugin; its result goes to `result`
  (relative to the run's result folder: beside the run log, named for it).
parameters:
  fovs: {type: list, default: [1, 2, 3], description: "FOV ids to calibrate, in this order"}
  half_width_deg: {type: float, default: 4.0, min: 0, description: half width of the grid (deg)}
  step_deg: {type: float, default: 0.25, min: 0.001, description: grid step (deg)}
  frames: {type: int, default: 30, min: 1, description: frames captured (and averaged) per point}
  settle_s: {type: float, default: 0.5, min: 0, description: wait after each move before capturing (s)}
  test_every: {type: int, default: 5, min: 0, description: every n-th point of a FOV is a test point (0 = none)}
  result: {type: str, default: calibration.json, description: calibration result file}
steps:
  - light: {on: true, level: 1.0}
  - loop:
      over: fovs
      as: fov
      steps:
        - select_fov: {fov: "${fov}"}
        - grid:
            half_width_deg: "${half_width_deg}"
            step_deg: "${step_deg}"
            frames: "${frames}"
            settle_s: "${settle_s}"
            test_every: "${test_every}"
        - checkpoint: {label: "FOV ${fov} done"}
  - light: {on: false}
  - analysis: {name: multifov_calibration, json: "${result}"}
  - report: {title: multi-FOV calibration, path: report.md}
