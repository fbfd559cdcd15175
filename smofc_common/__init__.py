"""What every layer shares: configuration, units, CAN frame I/O, real-time helpers."""

import os

# numpy's OpenBLAS would start a thread per CPU, each spinning for a while after every
# matrix product: the plant's 5x5 ones (re-discretised as the winding warms) then take
# the other CPU from the real-time loop beside the drive, or from a study's other worker.
# One thread does these as fast. Here, so that it is set before any of our modules loads
# numpy; what the caller set stands.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from smofc_common.compiled import attach  # noqa: E402

attach(__name__, __path__)
