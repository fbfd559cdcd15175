"""The real-time daemon: a thin shell (timing, bus I/O, supervision) around the core."""

from smofc_common.compiled import attach

attach(__name__, __path__)  # the controller node and the axes run compiled with the core
