"""Commissioning: measure the motor and its load over the bus (``smofc identify``)."""
