"""The machine a benchmark ran on, and its memory high-water mark.

``machine()`` reads the CPU model, cores, clock and SIMD width (``lscpu``, ``/proc/cpuinfo``)
and the float64 FLOP peak the benchmarks' fractions are quoted against: cores x clock x
float64 SIMD lanes x 2 (FMA), one FMA pipe a core. ``reset_hwm`` / ``hwm_mib`` reset and read
the process's peak resident memory (``VmHWM``).
"""

from __future__ import annotations

import os
import platform
import re
import subprocess
from pathlib import Path

import jax
import numpy as np

# RK4's stage sums per step, 44 states: three stage inputs y + a h k, and the final
# b-weighted sum (the FLOPs a step adds to its four vector-field evaluations)
RK4_COMBINE = 44 * (3 * 2 + 8)


def machine() -> dict:
    """CPU model, cores, clock, SIMD width, and the FLOP peak (float64)."""
    out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
    info = dict(re.findall(r"^([^:\n]+):\s*(.*)$", out, re.M))
    flags = info.get("Flags", "").split()
    cores = int(info.get("Core(s) per socket", "1")) * int(info.get("Socket(s)", "1"))
    mhz = info.get("CPU max MHz") or info.get("CPU MHz")
    if mhz is None:  # lscpu on this VM gives no clock; /proc/cpuinfo has the nominal one
        txt = Path("/proc/cpuinfo").read_text()
        mhz = re.search(r"cpu MHz\s*:\s*([\d.]+)", txt).group(1)
    ghz = float(mhz) / 1000.0
    simd = 8 if "avx512f" in flags else 4 if "avx2" in flags else 2  # float64 lanes
    fma = 2 if "fma" in flags else 1
    peak = cores * ghz * 1e9 * simd * fma
    family = int(info.get("CPU family", "0"))
    # AMD Zen 4/5 (families 25/26) and recent Intel have two FMA pipes per core; the issue's
    # formula counts one. Both are reported; the fraction is quoted against the formula.
    pipes = 2 if family in (25, 26) or "avx512f" in flags else 1
    return {
        "model": info.get("Model name", platform.processor()),
        "vendor": info.get("Vendor ID"),
        "cpu_family": family,
        "cores": cores,
        "clock_ghz": ghz,
        "simd_f64_lanes": simd,
        "fma": fma,
        "peak_flops": peak,
        "peak_flops_two_fma_pipes": peak * pipes,
        "peak_formula": f"{cores} cores x {ghz:.3f} GHz x {simd} lanes x {fma} (FMA)",
        "load_avg_start": os.getloadavg(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "devices": [str(d) for d in jax.devices()],
    }


def reset_hwm():
    try:
        Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        pass


def hwm_mib() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM"):
            return int(line.split()[1]) / 1024.0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
