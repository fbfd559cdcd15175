# The low-latency profile of the daemon (README, "Timing"): pinned to CPU 1, woken 300 us
# before each deadline and polling the rest, polling for the drive's answers. Costs about
# 40 % of CPU 1. Pair it with configs/drive-lowlatency.yaml (the drive on CPU 0).
# Measured with scripts/bench/loop_timing.py (row pinned_polling).
can: {interface: localbus, channel: imdu}
loop:
  wake_early_s: 0.0003
  spin_wait: true
realtime:
  cpus: [1]
