# The drive half of the low-latency profile (configs/lowlatency.yaml): pinned to CPU 0,
# polling from 300 us before each expected SYNC until that cycle's VOLTAGE_CMD is in.
can: {interface: localbus, channel: imdu}
drive:
  spin_us: 300
realtime:
  cpus: [0]
