name: sim_nosensor
description: Sim turntable and star simulator only (CLI tests with the installed plugins).
devices:
  turntable: {kind: turntable, plugin: sim}
  star: {kind: light_source, plugin: sim}
safety:
  turntable:
    outer: {min_deg: -10, max_deg: 10}
