"""An animation of the realistic walker's gait: ``python -m linsys.animation``.

The walker walks a few steps from its limit cycle; the upper panel draws the seven
links with the floor contacts that are active (filled circles), the lower panel the
interleg angle of the present step against the desired trajectory, whose final
straight line is the swing-leg retraction.  Written as a GIF (Pillow) or, when the
file name ends in ``.mp4`` and ffmpeg is installed, as an MP4.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation  # noqa: E402

LEG_COLOURS = ("tab:blue", "tab:orange")


def record_gait(walker, state, steps: int, floor_heights=None) -> list:
    """Walk ``steps`` steps from section state ``state``; return one sample per time step:
    ``(time [s], step number, time in the step [s], q, active contact names)``."""
    from symbolic.walker import Fall

    q, qd, active, anchors, pending = walker.section_state(state)
    heights = np.zeros(steps) if floor_heights is None else np.asarray(floor_heights, float)
    samples, clock = [], 0.0
    for k in range(steps):
        record = []
        step = walker.walk_step(q, qd, active, anchors, pending, floor_height=heights[k], record=record)
        samples += [(clock + t, k, t, qk, {c.name for c in contacts}) for t, qk, _, contacts, _ in record]
        if isinstance(step, Fall):
            break
        clock += step.step_time
        q, qd, active, anchors, pending = step.q, step.qd, list(step.active), step.anchors, step.pending
    return samples


def _leg_points(points, side):
    """Hip, knee, ankle, heel centre, toe centre of leg ``side`` (0 or 1) from the drawn points."""
    first = 2 + 4 * side
    return points[:, [1, first, first + 1, first + 2, first + 3]]


def animate(walker, state, steps: int, path: Path, fps: int = 25) -> Path:
    """Draw ``steps`` steps of ``walker`` from ``state`` into ``path`` (GIF or MP4)."""
    samples = record_gait(walker, state, steps)
    if not samples:
        raise RuntimeError("the walker produced no motion to draw")
    times = np.array([s[0] for s in samples])
    frames = [int(np.searchsorted(times, t)) for t in np.arange(0.0, times[-1], 1.0 / fps)]
    r = walker.parameters.foot_radius
    c = walker.control
    fig, (ax, ax_phi) = plt.subplots(2, 1, figsize=(6.4, 6.0), gridspec_kw={"height_ratios": [2.2, 1]})
    xs = [walker.mechanics.points(s[3])[0] for s in samples]
    x_lo, x_hi = min(map(np.min, xs)) - 0.15, max(map(np.max, xs)) + 0.15
    # the final straight line of the desired interleg angle: its slope is the retraction
    line_t = np.linspace(c.knot_fraction * c.step_time, 1.05 * c.step_time, 20)
    line_phi = c.interleg_angle + c.retraction_speed * c.interleg_angle / c.step_time * (line_t - c.step_time)

    def draw(i):
        t, k, t_step, q, names = samples[frames[i]]
        ax.clear()
        ax_phi.clear()
        ax.axhline(0.0, color="0.3", lw=1)
        points = walker.mechanics.points(q)
        ax.plot(points[0, :2], points[1, :2], "k-", lw=3)
        for side in (0, 1):
            leg = _leg_points(points, side)
            # legs swap labels at every heel strike: colour the physical leg, not the label
            colour = LEG_COLOURS[(side + k) % 2]
            ax.plot(leg[0, :3], leg[1, :3], "-", color=colour, lw=3)
            ax.plot(leg[0, 2:], leg[1, 2:], "-", color=colour, lw=1.5)
            for j, circle in ((3, "heel"), (4, "toe")):
                touching = f"{circle}_{side + 1}" in names
                ax.add_patch(plt.Circle(leg[:, j], r, fill=touching, color="tab:red" if touching else colour, lw=1))
        ax.set_xlim(x_lo, x_hi)
        ax.set_ylim(-0.05, 1.05)
        ax.set_aspect("equal")
        ax.set_title(
            f"realistic walker, retraction speed {c.retraction_speed:+.2f}: t = {t:.2f} s, step {k + 1}", fontsize=9
        )
        ax.text(x_lo + 0.02, 0.97, "filled red: floor contact", fontsize=7, va="top")
        rows = [s for s in samples if s[1] == k]
        t_all = np.array([s[2] for s in rows])
        phi = np.array([s[3][6] - s[3][3] for s in rows])  # swing minus stance upper leg
        ax_phi.plot(t_all, phi, color="0.8", lw=1)
        now = t_all <= t_step
        ax_phi.plot(t_all[now], phi[now], "k-", lw=1.5, label="interleg angle")
        ax_phi.plot(line_t, line_phi, "--", color="tab:green", lw=1.2, label="retraction line")
        ax_phi.plot([c.step_time], [c.interleg_angle], "o", color="tab:green", ms=4)
        ax_phi.axvline(t_step, color="tab:red", lw=0.8)
        ax_phi.set_xlim(0.0, 1.05 * c.step_time)
        ax_phi.set_ylim(-0.8, 0.8)
        ax_phi.set_xlabel("time since heel strike [s]")
        ax_phi.set_ylabel("interleg angle [rad]")
        ax_phi.legend(fontsize=7, loc="lower right")
        return []

    movie = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".mp4":
        writer = animation.FFMpegWriter(fps=fps)
    else:
        writer = animation.PillowWriter(fps=fps)
    movie.save(str(path), writer=writer)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m linsys.animation", description="Animate a few steps of the realistic seven-link walker's gait."
    )
    p.add_argument(
        "--retraction-speed", type=float, default=-0.5, help="normalized retraction speed, eq. (1) (default -0.5)"
    )
    p.add_argument("--steps", type=int, default=3, help="steps to draw (default 3)")
    p.add_argument("--fps", type=int, default=25, help="frames per second of real time (default 25)")
    p.add_argument("--out", type=Path, default=Path("walk.gif"), help="GIF, or MP4 with ffmpeg (walk.gif)")
    args = p.parse_args(argv)
    if not (math.isfinite(args.retraction_speed) and -3 < args.retraction_speed < 3):
        p.error(f"--retraction-speed must lie in (-3, 3), got {args.retraction_speed}")
    if not 1 <= args.steps <= 50:
        p.error(f"--steps must lie in 1..50, got {args.steps}")
    if not 1 <= args.fps <= 100:
        p.error(f"--fps must lie in 1..100, got {args.fps}")
    if args.out.suffix not in (".gif", ".mp4"):
        p.error(f"--out must end in .gif or .mp4, got {args.out.name}")
    from symbolic.fixed_point import fixed_point
    from symbolic.realistic_walker import RealisticSetup, designed_walker

    walker = designed_walker(RealisticSetup(retraction_speed=args.retraction_speed))
    state = fixed_point(walker).state
    print(animate(walker, state, args.steps, args.out, args.fps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
