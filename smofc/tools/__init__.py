"""The operator's tools on the bus (``smofc status``, ``ref``, ``clear``, ``estop``,
``inject``): argument parsing and printing over :mod:`smofc.client`, which does the
talking and the reading of frames."""
