name: multi_fov_sweep
description: >
  Continuous sweeps instead of the paper's stop-and-stare grid (docs/design.md, Continuous sweeps): the
  star simulator on, then per FOV the inner axis turns the FOV to the star (select_fov) and the outer axis
  sweeps lines of ±half_width_deg around the station's outer angle at a constant rate, one line per middle
  offset (alternating in direction), then the middle axis sweeps lines at a few outer offsets; every frame is
  its own point, at the stage angles latched at its exposure mid-time; every test_every-th point of a FOV
  (counted across its lines, as a grid counts its points) is a test point. Then the multi-FOV calibration and the report, as multi_fov_calibration.yaml does.
parameters:
  fovs: {type: list, default: [1, 2, 3], description: "FOV ids to calibrate, in this order"}
  outer_deg: {type: float, default: 30.0, description: "outer angle of the FOVs' stations (deg; -pitch of the nominal FOVs)"}
  half_width_deg: {type: float, default: 4.0, min: 0.1, description: half length of a line (deg)}
  rate_deg_s: {type: float, default: 1.0, min: 0.001, description: sweep rate (deg/s)}
  outer_lines: {type: list, default: [[-4, 1], [-3, -1], [-2, 1], [-1, -1], [0, 1], [1, -1], [2, 1], [3, -1], [4, 1]],
                description: "outer-axis lines: [middle angle (deg), direction +1 or -1]"}
  middle_lines: {type: list, default: [[-4, 1], [-2, -1], [0, 1], [2, -1], [4, 1]],
                 description: "middle-axis lines: [outer offset from outer_deg (deg), direction +1 or -1]"}
  test_every: {type: int, default: 5, min: 0, description: every n-th point of a FOV is a test point (0 = none)}
  result: {type: str, default: calibration.json, description: calibration result file}
steps:
  - light: {on: true, level: 1.0}
  - loop:
      over: fovs
      as: fov
      steps:
        - select_fov: {fov: "${fov}"}
        - loop:
            over: outer_lines
            as: line
            steps:
              - sweep:
                  axis: outer
                  from_deg: "${outer_deg - half_width_deg * line[1]}"
                  to_deg: "${outer_deg + half_width_deg * line[1]}"
                  rate_deg_s: "${rate_deg_s}"
                  at: {middle: "${line[0]}"}
                  test_every: "${test_every}"
        - loop:
            over: middle_lines
            as: line
            steps:
              - sweep:
                  axis: middle
                  from_deg: "${-half_width_deg * line[1]}"
                  to_deg: "${half_width_deg * line[1]}"
                  rate_deg_s: "${rate_deg_s}"
                  at: {outer: "${outer_deg + line[0]}"}
                  test_every: "${test_every}"
        - checkpoint: {label: "FOV ${fov} done"}
  - light: {on: false}
  - analysis: {name: multifov_calibration, json: "${result}"}
  - report: {title: multi-FOV calibration (sweeps), path: report.md}
