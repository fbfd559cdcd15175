"""Unit conversions written once (the wire and the operator speak rpm; the models rad/s)."""

import math

RPM_PER_RAD_S = 60.0 / (2.0 * math.pi)
RAD_S_PER_RPM = 2.0 * math.pi / 60.0
