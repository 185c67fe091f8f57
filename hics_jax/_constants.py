"""Physical constants, each defined once for the whole package."""

GRAVITY = 9.80665  # standard gravity, m/s² (ISO 80000-3); the lap simulator's calibration uses it

# Bytes per road node and seed while a road is built and driven: left and right heights and
# slopes (4 float64 values), and the generator's FFT coefficients and temporaries, about five
# tables more. Measured: 196 B per node between 4000 s and 8000 s runs at 25 m/s. The memory
# budget of the ``hics`` command and the engine's side-by-side rule both size roads by it.
ROAD_NODE_BYTES = 4 * 8 * 6
