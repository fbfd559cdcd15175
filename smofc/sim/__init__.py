"""Lockstep simulation: the drive's plant and sensors and the control core in one process."""

from smofc_common.compiled import attach

attach(__name__, __path__)
