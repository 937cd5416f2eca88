name: sim_inclinometer
description: The example inclinometer (tests/inclinometer_plugin) on the simulated turntable.
devices:
  table:
    kind: turntable
    plugin: sim
    settings:
      axes:
        outer: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50, settle_s: 0.1}
  inclinometer:
    kind: inclinometer
    plugin: sim_inclino
    settings: {mounted_on: table, rate_hz: 200, bias_deg: 0.12, scale: 0.003, noise_deg: 0.002}
safety:
  table:
    outer: {min_deg: -60, max_deg: 60}
nominal:
  inclino: {bias_deg: 0.0, scale: 0.0}
