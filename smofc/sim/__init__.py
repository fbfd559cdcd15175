"""Lockstep simulation: the drive's plant and sensors and the control core in one process."""
