"""Unit conversions written once (the wire and the operator speak rpm; the models rad/s)."""

import math
from typing import Final

# Final: constants in C where the core is compiled (smofc_common/compiled.py), not a
# dictionary lookup per use
RPM_PER_RAD_S: Final = 60.0 / (2.0 * math.pi)
RAD_S_PER_RPM: Final = 2.0 * math.pi / 60.0
