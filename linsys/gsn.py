"""``python -m linsys.gsn``: sweep a walker over retraction speeds and report the GSN.

The command line lives in :mod:`linsys.commands`; the norm itself in
:mod:`linsys.gait_sensitivity`.  Run ``python -m linsys.gsn --help`` for options.
"""

#: what the sweep's workers import: its tasks' module
PRELOAD = ("linsys.sweep",)
#: the norm's functions, importable from here as before (loaded when first asked for, so that
#: the command starts its workers before python-control and the models load)
_NORM = ("gait_sensitivity_norm", "gsn_by_sum", "inverse_gsn_mm")


def __getattr__(name):
    if name in _NORM:
        from . import gait_sensitivity

        return getattr(gait_sensitivity, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def main(argv=None) -> int:
    from .cli import prepare_workers

    prepare_workers(argv, preload=PRELOAD)
    from .commands import gsn_command

    return gsn_command(argv)


if __name__ == "__main__":
    raise SystemExit(main())
