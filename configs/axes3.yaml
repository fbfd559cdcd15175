# Three axes on one bus and one SYNC (scripts/demo_axes.sh): three drives started as
# `smofc drive --node 1|2|3`, one `smofc run` for all. Each axis has its own observer,
# detector and cascade; an axis's core: keys go over the top-level core:, the rest comes
# from it. loop.stop_together (the default) stops every axis when one stops.
can: {interface: localbus, channel: imdu}
core:
  reference: {profile: ramp_hold, speed_rpm: 100.0, ramp_s: 2.0}
axes:
  - node: 1
  - node: 2
    core:
      reference: {speed_rpm: 200.0}
  - node: 3
    core:
      reference: {speed_rpm: -150.0, ramp_s: 3.0}
