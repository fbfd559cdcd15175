# scripts/demo.sh: the built-in defaults (the robust preset; supervision included: 3
# missing samples stop the motor, no automatic recovery) with the paper's ramp to
# 100 rpm, on the host-local bus.
can: {interface: localbus, channel: imdu}
core:
  reference: {profile: ramp_hold, speed_rpm: 100.0, ramp_s: 2.0}
