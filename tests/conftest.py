"""The whole suite's settings, made before any test module imports numpy.

numpy's bundled OpenBLAS picks its kernels by the CPU when it loads (DYNAMIC_ARCH): an Intel
Xeon with AVX-512 gets the SkylakeX kernels, an AMD EPYC the Haswell ones. Their products and
solves round differently, and a step map's located events carry that into the last digits of
everything after them: the realistic walker's stored steps differ by up to 4.2e-10 in the
next state or the step time between the two, its central-difference multipliers by 3e-5 of
their size (measured on an AMD EPYC; ``test_another_blas_kernel_changes_a_step_only_by_rounding``
holds the steps to that size). The numbers the suite stores (the realistic steps and falls, the co-simulated
heel strikes bit for bit, the sweep's table) are the Haswell kernels', which every x86-64 CPU
with AVX2 runs, so the suite asks OpenBLAS for them there and says so in its header.
"""

import os
import sys

#: the kernels of the stored numbers, and the CPU features they need
KERNEL, NEEDS = "Haswell", {"avx2", "fma"}


def cpu_flags() -> set:
    """The CPU's feature flags (empty where /proc/cpuinfo is not there)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("flags"):
                    return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


#: what the kernels are and why, for the header
if "numpy" in sys.modules:
    KERNELS = "the CPU's (numpy was loaded before the suite could choose them)"
elif NEEDS <= cpu_flags():
    before = os.environ.get("OPENBLAS_CORETYPE")
    os.environ["OPENBLAS_CORETYPE"] = KERNEL  # the test processes and Dask workers inherit it
    KERNELS = f"{KERNEL}, the stored numbers'" + (f" (instead of {before})" if before not in (None, KERNEL) else "")
else:
    KERNELS = f"the CPU's: it cannot run the stored numbers' {KERNEL} kernels"


def pytest_report_header(config):
    return f"numpy's OpenBLAS kernels: {KERNELS}"
