"""The control core: pure, deterministic step functions (no sockets, no clocks).

The daemon, the lockstep simulator and the tests all call this code; nothing here
knows where its measurements come from.
"""

from smofc_common.compiled import attach

attach(__name__, __path__)
