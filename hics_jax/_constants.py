"""Physical constants, each defined once for the whole package."""

GRAVITY = 9.80665  # standard gravity, m/s² (ISO 80000-3); the lap simulator's calibration uses it
