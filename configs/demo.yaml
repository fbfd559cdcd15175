# scripts/demo.sh: the default daemon, with room for this VM's scheduling hiccups
# (10 missing samples before SAFE_STOP, back by itself when the drive answers again).
can: {interface: localbus, channel: imdu}
loop:
  missing_limit: 10
  auto_recover: true
core:
  reference: {profile: ramp_hold, speed_rpm: 100.0, ramp_s: 2.0}
  fdi: {threshold_rpm: 8.0, policy: robust}
