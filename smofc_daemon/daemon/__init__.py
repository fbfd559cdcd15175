"""The real-time daemon: a thin shell (timing, bus I/O, supervision) around the core."""
