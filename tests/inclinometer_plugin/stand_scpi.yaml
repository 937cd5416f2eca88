name: scpi_inclinometer
description: >
  The example inclinometer (tests/inclinometer_plugin), which reads its stage's position inside capture,
  on the emulated SCPI turntable (socket:// on loopback, started by this file), whose replay re-parses
  the recorded bytes through the real driver.
devices:
  table:
    kind: turntable
    plugin: scpi
    settings:
      limits:
        outer: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}
        middle: {min_deg: -90, max_deg: 90, max_rate_deg_s: 20, max_accel_deg_s2: 50}
        inner: {min_deg: -360, max_deg: 360, max_rate_deg_s: 30, max_accel_deg_s2: 60}
      timeout_s: 1.0                # loopback answers in a millisecond; 1 s rides out the host pausing the emulator threads
      poll_s: 0.002
      stall_s: 0.5
      emulator: {speed: 50, settle_s: 0.05}
  inclinometer:
    kind: inclinometer
    plugin: sim_inclino
    settings: {mounted_on: table, rate_hz: 1000, bias_deg: 0.12, scale: 0.003, noise_deg: 0.002}
safety:
  table:
    outer: {min_deg: -60, max_deg: 60}
nominal:
  inclino: {bias_deg: 0.0, scale: 0.0}
