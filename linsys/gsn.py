"""``python -m linsys.gsn``: sweep a walker over retraction speeds and report the GSN.

The command line lives in :mod:`linsys.commands`; the norm itself in
:mod:`linsys.gait_sensitivity`.  Run ``python -m linsys.gsn --help`` for options.
"""

from .gait_sensitivity import gait_sensitivity_norm, gsn_by_sum, inverse_gsn_mm  # noqa: F401


def main(argv=None) -> int:
    from .commands import gsn_command

    return gsn_command(argv)


if __name__ == "__main__":
    raise SystemExit(main())
