"""The nominal motor and rig, once: the plant's defaults (``hw/plant.py``) and the
controller's nominal model (``smofc_daemon/core/config.py``) both read them here.

Table I of the paper (its motor parameters) is lost in our copy. These are a 24 V,
~100 W class brushed servo (Pittman 14204S006 datasheet: R, Kt = Kb, rotor J, friction),
total J and B for a belt-coupled disc (mechanical time constant ~0.2 s), and an
*effective* armature inductance of 10 mH (the motor's own 1.6 mH plus the series choke a
linear-amplifier rig uses), so that L/R = 10 ms is well above the 2 ms sample.
"""

from __future__ import annotations

#: (value, unit, what it is): the drive guide's table is generated from this
NOMINAL: dict[str, tuple[float, str, str]] = {
    "R": (1.01, "ohm", "armature resistance at ambient temperature"),
    "L": (10e-3, "H", "effective armature inductance (motor 1.6 mH + series choke)"),
    "Kt": (0.0612, "N m/A", "torque constant"),
    "Kb": (0.0612, "V s/rad", "back-emf constant (= Kt in SI)"),
    "J": (6.5e-4, "kg m^2", "total inertia, rotor + belt + disc"),
    "B": (1e-4, "N m s/rad", "total viscous friction"),
    "Tc": (0.02, "N m", "Coulomb friction"),
    "Ts": (0.026, "N m", "static (breakaway) friction"),
    "friction_eps": (0.05, "rad/s", "zero-speed smoothing width of the friction"),
    "max_voltage_v": (24.0, "V", "amplifier rail"),
    "max_current_a": (4.0, "A", "amplifier current limit"),
    "alpha": (0.00393, "1/K", "copper resistance coefficient"),
    "R_th": (8.0, "K/W", "winding-to-ambient thermal resistance"),
    "C_th": (12.0, "J/K", "winding heat capacity (~30 g of copper)"),
    "T_amb": (25.0, "degC", "ambient temperature"),
}


def nominal(name: str) -> float:
    """The nominal value of ``name`` (a key of NOMINAL), in its unit."""
    return NOMINAL[name][0]
