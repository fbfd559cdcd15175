# Simulated IMDU drive (smofc drive). Every key is optional; these are the built-in
# defaults. Units: SI (V, A, ohm, H, N m, rad/s, kg m^2, s) unless a key says otherwise.
can:                      # keyword arguments of can.Bus
  interface: localbus     # host-local bus; on a real rig: socketcan (see configs/can-socketcan.yaml)
  channel: imdu

plant:
  motor:                  # Pittman 14204S006-class servo + belt-coupled disc (Table I of the paper is lost)
    R: 1.01               # ohm, at ambient
    L: 0.010              # H, effective (motor 1.6 mH + series choke): L/R = 10 ms > 2 ms sample
    Kt: 0.0612            # N m/A
    Kb: 0.0612            # V s/rad
    J: 6.5e-4             # kg m^2, rotor + belt + disc (mechanical time constant ~0.2 s)
    B: 1.0e-4             # N m s/rad
  friction:               # Stribeck: [Tc + (Ts - Tc) exp(-(w/ws)^2)] tanh(w/eps)
    Tc: 0.02              # N m
    Ts: 0.026             # N m
    ws: 0.5               # rad/s
    eps: 0.05             # rad/s
  ripple:                 # belt torque ripple: amplitude sin(cycles_per_rev theta + phase)
    - {amplitude: 0.003, cycles_per_rev: 1, phase: 0.0}     # pulley eccentricity
    - {amplitude: 0.0015, cycles_per_rev: 20, phase: 0.0}   # belt teeth
  loads: []               # e.g. - {kind: step, at_s: 12.0, magnitude: 0.05}
  amplifier:
    max_voltage_v: 24.0   # V
    max_current_a: 4.0    # A
    current_limit_tau_s: 2.0e-4  # s
  thermal:
    enabled: true         # R = R0 (1 + alpha (T - T_amb)), C_th dT/dt = i^2 R - (T - T_amb)/R_th
    alpha: 0.00393        # 1/K (copper)
    R_th: 8.0             # K/W
    C_th: 12.0            # J/K (~30 g of copper)
    T_amb: 25.0           # degC
    T_start: 25.0         # degC
  scale: {r_scale: 1.0, l_scale: 1.0, k_scale: 1.0, j_scale: 1.0, b_scale: 1.0}
  substep_us: 50          # us; exact ZOH of the linear part, Delta re-evaluated each sub-step

sensors:
  encoder_cpr: 40000      # counts/rev: 10,000 lines x4 -> 0.75 rpm per count at 2 ms
  speed_window_s: 0.002     # s, count difference over this fixed window gives speed_meas
  current_noise_rms_a: 0.005  # A
  speed_noise_rms_rpm: 0.0    # rpm of white noise on speed_meas (a noisy sensor; 0: quantisation only)
  adc_bits: 16            # DS1104 16-bit ADC
  adc_full_scale_a: 10.0    # A at full scale (+-)
  seed: 1

drive:
  cmd_timeout_s: 0.020      # s without a valid VOLTAGE_CMD -> 0 V, WATCHDOG latched
  heartbeat_period_s: 0.1   # s
  allow_fault_injection: true
  accept_remote_commands: true   # obey CTRL_COMMAND CLEAR / ESTOP (refused ones are counted)
  send_truth: true        # DRIVE_TRUTH, simulation only
  spin_us: 0              # busy-poll from this long before each expected SYNC until its command (0: sleep)
  presync_us: 2000        # latch the next sample once the command is in and the SYNC is due within this long (us)
  yield_after_answers: true  # sched_yield() after the SYNC's answers (a controller on this CPU reads them first)

realtime:                 # the daemon's shape (configs/default.yaml)
  priority: 70            # SCHED_FIFO, applied when permitted (0: normal scheduling); below the daemon's 80
  nice: -10               # CFS nice value under normal scheduling
  cpus: []                # CPU affinity (empty: all); with a polling daemon pin the two apart
  lock_memory: false      # mlockall
  timer_slack_ns: 50000   # the kernel's default
