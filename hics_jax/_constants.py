"""Physical constants, each defined once for the whole package."""

GRAVITY = 9.80665  # standard gravity, m/s² (ISO 80000-3); the lap simulator's calibration uses it

# Bytes per road node and seed while a road is built and driven: left and right heights and
# slopes (4 float64 values), and the generator's FFT coefficients and temporaries, about five
# tables more. Measured: 196 B per node between 4000 s and 8000 s runs at 25 m/s. The memory
# budget of the ``hics`` command and the engine's side-by-side rule both size roads by it.
ROAD_NODE_BYTES = 4 * 8 * 6

# A thread of setups solved side by side holds its own chunk of roads; the engine solves
# setups side by side only while a thread's roads stay under this many bytes (so that doing
# so never multiplies a run that was sized to fit memory), and the ``hics`` command's memory
# budget counts a pair's two threads below it.
SIDE_BY_SIDE_ROAD_BYTES = 256 * 2**20
