"""Session fixtures of the FMU tests: what costs a compilation or a co-simulation is made once."""

import pytest

from fmu.controller_fmu import build_controller_fmu
from fmu.cosimulation import co_simulate
from fmu.export import build_fmu
from symbolic.fixed_point import fixed_point
from symbolic.realistic_walker import RealisticSetup, designed_walker


@pytest.fixture(scope="session")
def walker():
    return designed_walker(RealisticSetup())


@pytest.fixture(scope="session")
def drives_fmu(tmp_path_factory):
    """The drives' FMI 2.0 FMU."""
    return build_fmu(tmp_path_factory.mktemp("drives"))


@pytest.fixture(scope="session")
def controller_fmus(tmp_path_factory, walker):
    """The controller's FMUs for the designed gait, by FMI version."""
    out = tmp_path_factory.mktemp("controller")
    return {
        v: build_controller_fmu(out / f"MetaController{v[0]}.fmu", walker.control, fmi_version=v)
        for v in ("2.0", "3.0")
    }


@pytest.fixture(scope="session")
def recorded_trace(walker, drives_fmu):
    """Three steps of the virtual Meta (co_simulate), what its controller read and commanded
    every millisecond."""
    trace = []
    result = co_simulate(drives_fmu, walker, fixed_point(walker).state, steps=3, trace=trace)
    assert result.fall is None
    return trace, result
