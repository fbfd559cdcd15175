"""The drive side: the plant, its sensors and fault stage, the drive emulator."""

from smofc_common.compiled import attach

attach(__name__, __path__)
