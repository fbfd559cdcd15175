# The controller daemon (smofc run). Every key is optional; these are the built-in
# defaults: the paper's ramp-and-hold to 100 rpm with an 8 rpm threshold.
can: {interface: localbus, channel: imdu}   # configs/can-socketcan.yaml for vcan0 / a real bus
loop:
  collect_window_s: 0.0012   # s after SYNC to wait for DRIVE_ENCODER + DRIVE_CURRENT
  wake_early_s: 0.0          # s: sleep to this long before each deadline, poll the rest (configs/lowlatency.yaml)
  spin_wait: false         # busy-poll for them (pin daemon and drive to different CPUs first)
  missing_limit: 10        # consecutive missing/stale samples -> SAFE_STOP (20 ms: the drive's watchdog)
  drive_heartbeat_timeout_s: 0.35   # s
  status_decimation: 1     # CTRL_STATUS / CTRL_SIGNALS every N ticks
  start_ticks: 50          # good samples in a row before RUNNING (at start and on clear)
  auto_recover: false      # leave SAFE_STOP by itself when a transient cause is gone (else: smofc clear)
  recover_holdoff_s: 5.0     # s: a stop within this long of an automatic recovery waits for smofc clear
  restart_ramp_s: 0.5      # s: after SAFE_STOP the reference rejoins from the measured speed (bumpless)
  max_speed_rpm: 6000.0    # a sample beyond this is not physical: dropped, counted (implausible)
  max_current_a: 10.0      # A, the ADC's full scale
realtime:
  priority: 80             # SCHED_FIFO, applied when permitted (0: normal scheduling); above the drive's 70
  nice: -10                # CFS nice value under normal scheduling
  cpus: []
  lock_memory: false       # mlockall
  timer_slack_ns: 1000
security:
  accept_remote_reference: true
  accept_remote_commands: true
core:
  preset: robust           # robust (default: online R and Kb, adaptive threshold, CUSUM) | paper (configs/paper.yaml)
  period_s: 0.002
  reference: {profile: ramp_hold, speed_rpm: 100.0, ramp_s: 2.0}
  fdi: {threshold_rpm: 8.0}
  controller: {kind: itsm}
  thermal: {C_th: 12.0, R_th: 8.0, T_amb: 25.0}   # the winding (J/K, K/W, degC; your motor's datasheet): R in use follows its heat
telemetry:
  rerun: "off"             # off | spawn | connect[=URL] | serve[=HOST] | save=FILE.rrd (quoted: YAML reads off as false)
  capacity: 65536          # samples in the ring between loop and telemetry process (131 s at 500 Hz)
  batch_s: 0.1             # s between sends to Rerun
  sched_idle: true         # the telemetry process gets only CPU nobody else wants (drops under full load, counted)
  nice: 10                 # its nice value when sched_idle is false
  ready_timeout_s: 5.0     # s the loop waits for the telemetry process to start (then runs; samples wait in the ring)
