#!/usr/bin/env bash
# Run COMMAND with an empty /tmp, in a mount namespace of its own (run.sh starts it under
# `unshare -m`): for the systemd guest, whose root is this host's file system. At boot its
# systemd-tmpfiles-setup.service empties /tmp, which on that read-only 9p root means
# walking every file of this host's /tmp over the emulated link (measured: 59 s for the
# 63,000 files a working day had left there). The host's /tmp is untouched.
#   empty-tmp.sh COMMAND...
set -eu
mount -t tmpfs -o mode=1777 smofc-vm-tmp /tmp
exec "$@"
