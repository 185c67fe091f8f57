"""The two 7-DOF car models as pure JAX functions: geometry, damper law, loads, dynamics,
linearisation and modes. The models know nothing of roads, solvers or the CLI."""

from ._car import (
    CarModel,
    acceleration,
    build_model,
    dissipated_power,
    element_forces,
    gravity_stiffness,
    mechanical_energy,
    static_equilibrium,
    suspension_stiffness,
    total_tyre_loads,
    tyre_loads,
    tyre_loads_linear,
)
from ._contact import contact_force, lifted, static_wheel_loads, stop_force
from ._damper import damper_force, damper_force_exact, damper_force_smooth, low_speed_rate
from ._geometry import (
    COORDINATES,
    WHEELS,
    corner_heights,
    corner_matrix,
    deflection_matrix,
    mass_diagonal,
    wheel_selector,
)
from ._his import UNITS, his_unit_map, modal_signs, t_matrix, unit_displacements
from ._linear import Mode, frequency_response, linear_matrices, modes, state_space
from ._loads import aero_downforce, generalized_loads, weight_transfer_terms

__all__ = [
    "COORDINATES",
    "UNITS",
    "WHEELS",
    "CarModel",
    "Mode",
    "acceleration",
    "aero_downforce",
    "build_model",
    "contact_force",
    "corner_heights",
    "corner_matrix",
    "damper_force",
    "damper_force_exact",
    "damper_force_smooth",
    "deflection_matrix",
    "dissipated_power",
    "element_forces",
    "frequency_response",
    "generalized_loads",
    "gravity_stiffness",
    "his_unit_map",
    "lifted",
    "linear_matrices",
    "low_speed_rate",
    "mass_diagonal",
    "mechanical_energy",
    "modal_signs",
    "modes",
    "state_space",
    "static_equilibrium",
    "static_wheel_loads",
    "stop_force",
    "suspension_stiffness",
    "t_matrix",
    "total_tyre_loads",
    "tyre_loads",
    "tyre_loads_linear",
    "unit_displacements",
    "weight_transfer_terms",
    "wheel_selector",
]
