# scripts/demo.sh: the built-in defaults (supervision included: 3 missing samples stop the
# motor, no automatic recovery), with the paper's ramp to 100 rpm and the robust switching
# policy (the paper's follows single-sample residual peaks after a re-admission).
can: {interface: localbus, channel: imdu}
core:
  reference: {profile: ramp_hold, speed_rpm: 100.0, ramp_s: 2.0}
  fdi: {threshold_rpm: 8.0, policy: robust}
