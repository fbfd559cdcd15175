#!/usr/bin/env bash
# Inside the guest, before the command: ksoftirqd under SCHED_FIFO 90, above the stack's
# 70/80. vcan's frames reach their sockets in the NET_RX softirq; once the kernel defers it
# to ksoftirqd (a SCHED_OTHER thread per CPU), a stack that keeps both emulated CPUs busy
# at SCHED_FIFO holds every delivery back until the real-time throttle lets ksoftirqd run:
# three drives there then read no SYNC for 0.7-1.8 s together, and the three-axis test's
# axes stopped on samples_missing. Measured side by side (scripts/bench/guest_softirq.sh,
# docs/guide/daemon.md): 3.5-17 % of samples missed at normal priority, 0.9-1.9 % at 90.
for p in $(pgrep ksoftirqd); do chrt -f -p 90 "$p" || echo "guest-rt: ksoftirqd $p stays at normal priority" >&2; done
