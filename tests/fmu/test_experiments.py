"""The virtual prototype's experiments give the numbers they gave before they walked through
:class:`fmu.cosimulation.VirtualMeta` (they called the master loop directly then)."""

import pytest

from fmu.experiments import effective_retraction_task, response_task

#: rows of ``effective_retraction_task`` (desired -0.5, 8 steps, 0.5 mm, seed 0) and of
#: ``response_task`` (desired -0.5, trial 1, 4 warm-up steps) at commit d6a9920, each float
#: written out with ``float.hex``, on OpenBLAS's SkylakeX kernels; the code at 61a5e3c gave them
#: bit for bit there (OPENBLAS_CORETYPE=SkylakeX on an AMD EPYC), and these are the numbers on
#: the Haswell kernels that tests/conftest.py asks for, each event located on the part that
#: turned negative (step_loop.c) by symbolic.roots.event_root (the walks are as sensitive as
#: test_cosimulation.PREVIOUS_LOOP says: this trial's GSN moved from 214.7 to 173.9), and with
#: the bias in d'Alembert's form and the mass matrix factorized leaves first (symbolic.multibody,
#: the same equations to rounding: the GSN of this one trial moved from 173.9 to 323.1, the
#: effective retraction speed from -0.537 to -0.571), and with the constraint algebra in Delassus
#: form (symbolic.seven_link.Delassus, accelerations moved by 5e-16 of their size: the GSN moved
#: from 323.1 to 155.6, the effective retraction speed from -0.571 to -0.562)
BEFORE = {
    "retraction": {
        "step_times": [
            "0x1.8b43958106253p-1",
            "0x1.a8f5c28f5c03bp-1",
            "0x1.95810624dcfe2p-1",
            "0x1.a7ef9db22cdb0p-1",
            "0x1.9374bc6a7ecb8p-1",
            "0x1.a353f7ced9b08p-1",
            "0x1.8dd2f1a9fc798p-1",
            "0x1.9fbe76c8b4d20p-1",
        ],
        "interleg_angles": [
            "0x1.2d0f70e46d33cp-1",
            "0x1.21b8e89bce896p-1",
            "0x1.28fd4d79557f4p-1",
            "0x1.22407140ae7e0p-1",
            "0x1.2975b420129c3p-1",
            "0x1.23a13fc37069cp-1",
            "0x1.2b8905a91ba8cp-1",
            "0x1.24ee7e6883064p-1",
        ],
        "fit_slope": "-0x1.78bcd04d1074ap-2",
        "fit_offset": "0x1.bde570b1b997ap-1",
        "effective_retraction_speed": "-0x1.1fc68ccce48acp-1",
    },
    "response": {
        "warmup_step_times": [
            "0x1.8b43958106253p-1",
            "0x1.a666666666417p-1",
            "0x1.90624dd2f179ap-1",
            "0x1.a24dd2f1a9c94p-1",
        ],
        "deviations": [
            "-0x1.a9fbe76c8b100p-7",
            "-0x1.5c28f5c2897a0p-4",
            "0x1.a9fbe76ca5680p-6",
            "-0x1.47ae147a7ba00p-8",
            "-0x1.eb851eb839180p-6",
            "0x1.cac08312d5600p-8",
            "-0x1.26e978d509fc0p-5",
        ],
        "gsn": "0x1.3727f19249db0p+7",
    },
}


def _hex(value):
    return [float(v).hex() for v in value] if isinstance(value, list) else float(value).hex()


def test_the_experiments_numbers_are_unchanged(drives_fmu):
    fmu = str(drives_fmu)
    rows = {
        "retraction": effective_retraction_task(
            {"retraction_speed": -0.5, "steps": 8, "roughness_mm": 0.5, "seed": 0, "fmu": fmu}
        ),
        "response": response_task(
            {"retraction_speed": -0.5, "trial": 1, "warmup": 4, "roughness_mm": 0.5, "seed": 0, "fmu": fmu}
        ),
    }
    for name, expected in BEFORE.items():
        assert rows[name]["fall"] is None
        assert {key: _hex(rows[name][key]) for key in expected} == expected


def test_the_gsn_over_a_cycle_of_a_one_step_gait_is_the_gsn():
    """The simple walker's gait taken one, two and three steps at a time: the GSN of a floor step
    before a cycle, over every step of it, is the walker's own."""
    from fmu.cosimulation import Cycle
    from fmu.experiments import cycle_inverse_gsn_mm
    from linsys.sweep import analyse_gait
    from symbolic.fixed_point import fixed_point
    from symbolic.simple_walker import SimpleWalker, SimpleWalkerParameters

    walker = SimpleWalker(SimpleWalkerParameters(retraction_speed=-0.35))
    gait = analyse_gait(walker)
    for steps in (1, 2, 3):
        cycle = Cycle(walker, steps)
        assert cycle_inverse_gsn_mm(cycle, fixed_point(cycle, guess=gait.fixed_point.state)) == pytest.approx(
            gait.inverse_gsn_mm, rel=1e-12
        )


def test_the_prototype_takes_its_controller_from_the_control_changes(drives_fmu):
    """The virtual Meta's controller reads its gains, knots and push-off from the walker's
    controller, so a task's ``control`` changes what the prototype walks: the same floor, other
    steps; and a bad change is refused before any walking."""
    from fmu.experiments import _with_control

    task = {"retraction_speed": -0.5, "steps": 8, "roughness_mm": 0.5, "seed": 0, "fmu": str(drives_fmu)}
    changed = effective_retraction_task({**task, "control": [["hip_gains", [397.2, 28.4]], ["push_off_range", 0.43]]})
    assert changed["fall"] is None and len(changed["step_times"]) == 8
    before = [float.fromhex(h) for h in BEFORE["retraction"]["step_times"]]
    assert max(abs(a - b) for a, b in zip(changed["step_times"], before)) > 1e-3
    assert _with_control([task], ()) == [task]  # the default controller's tasks keep their keys
    with pytest.raises(ValueError, match="not a RealisticControl field"):
        _with_control([task], {"knee_gain": 1.0})
