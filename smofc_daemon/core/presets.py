"""Named presets of the control core: what ``core.preset`` (``--preset NAME`` of ``smofc
sim`` and ``smofc run``, ``core: {preset: NAME}`` in a config, ``configs/paper.yaml``) puts
under the keys a config gives.

``robust`` is the default and is the dataclass defaults themselves (core/config.py): it
holds zero false alarms over the plant-error grid (R -20 .. +30 %, Kb = Kt
+-5 %, J -30 .. +50 %, B x0.5 .. x3, friction +-50 %, load steps to 0.07 N m, every
reference profile; tests/test_robust_default.py). ``paper`` is the paper's configuration
(Sec. III-IV: fixed model, absolute 8 rpm threshold followed sample by sample) as the
reproduction (``smofc experiment paper``) has always run it.
"""

from __future__ import annotations

from typing import Any

PRESETS: dict[str, dict[str, Any]] = {
    "robust": {},
    "paper": {
        "observer": {"load_adaptation": 3.0},
        "fdi": {
            "threshold_mode": "absolute",
            "detector": "threshold",
            "residual_filter_s": 0.0,
            "fast_drift_rpm": None,
            "cusum_drift_rpm": 2.0,
            "cusum_h_rpm_s": 1.0,
            "policy": "paper",
            "debounce_s": 0.01,
            "readmit_s": 1.0,
            "instant_factor": None,
        },
        "rls": {
            "enabled": False,
            "identify_kb": False,
            "commissioning_s": 0.0,
            "tracking_forgetting": None,
            "max_rate_per_s": None,
        },
        "thermal": {"enabled": False},
    },
}
