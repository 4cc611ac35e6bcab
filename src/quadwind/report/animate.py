"""Look at a flight: the vehicle moving along its path (``quadwind animate RUN_DIR``).

A matplotlib animation of a run's ``timeseries.parquet``: the desired path, the flown trail,
the vehicle's body axes and rotors (drawn enlarged so they show at the path's scale; the
title says by how much), the desired point, the wind vector at the vehicle, and a time
cursor.  Written as MP4 (with ffmpeg), GIF (Pillow) or a self-contained HTML page
(``Animation.to_jshtml``, no encoder needed).  At most :data:`MAX_FRAMES` frames (or the
number asked for, up to :data:`MAX_FRAMES_ALLOWED`), evenly spaced in time.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..outdir import write_atomic
from .figures import _plt

MAX_FRAMES = 120
MAX_FRAMES_ALLOWED = 1000  # a GIF's frames are all held in memory, ~0.55 MB each
DPI = 72
FORMATS = (".mp4", ".gif", ".html")
#: Written into every file of an animation (a GIF comment, a PNG text chunk, an HTML comment,
#: MP4 metadata): ``--force`` replaces a file that carries it, and no other.
SIGNATURE = "written by quadwind animate"


def frame_path(out: Path) -> Path:
    """The still written beside an animation ``out`` (its middle frame, for reports)."""
    return out.with_name(f"{out.stem}-frame.png")


def signed(path: Path) -> bool:
    """Whether the file ``path`` carries :data:`SIGNATURE` (near its start, or its end)."""
    mark = SIGNATURE.encode()
    try:
        with open(path, "rb") as f:
            if mark in f.read(1 << 16):
                return True
            f.seek(0, 2)
            f.seek(max(f.tell() - (1 << 16), 0))
            return mark in f.read()
    except OSError:
        return False


# matplotlib's player draws its buttons with Font Awesome icons from a CDN: offline (or
# behind a firewall) they are blank boxes.  Plain glyphs (in every font) show everywhere.
BUTTON_GLYPHS = {
    "fa fa-minus": "&minus;",
    "fa fa-fast-backward": "|&lt;",
    "fa fa-step-backward": "&lt;",
    "fa fa-play fa-flip-horizontal": "&#x25C0;",
    "fa fa-pause": "||",
    "fa fa-play": "&#x25B6;",
    "fa fa-step-forward": "&gt;",
    "fa fa-fast-forward": "&gt;|",
    "fa fa-plus": "+",
}


def offline_buttons(page: str) -> str:
    """``page`` (``to_jshtml`` output) with each icon replaced by its glyph."""
    for cls, glyph in BUTTON_GLYPHS.items():
        # without the fa classes, so that an online page does not draw the icon as well
        page = page.replace(f'<i class="{cls}"></i>', f'<i class="glyph">{glyph}</i>')
    return page


def _rot(q):
    e0, e1, e2, e3 = q
    c = 2.0 * e0 * e0 - 1.0
    return np.array(
        [
            [c + 2 * e1 * e1, 2 * (e1 * e2 - e0 * e3), 2 * (e1 * e3 + e0 * e2)],
            [2 * (e1 * e2 + e0 * e3), c + 2 * e2 * e2, 2 * (e2 * e3 - e0 * e1)],
            [2 * (e1 * e3 - e0 * e2), 2 * (e2 * e3 + e0 * e1), c + 2 * e3 * e3],
        ]
    )  # Eq. (23), body to earth


def animate(
    ts: dict,
    rotors: np.ndarray,
    out: Path,
    title: str = "",
    fps: int = 12,
    frames: int = MAX_FRAMES,
) -> Path:
    """Render the run ``ts`` (columns) with rotor positions ``rotors`` (n x 3, body, m);
    at most ``frames`` frames, evenly spaced in time."""
    out = Path(out)
    if out.suffix.lower() not in FORMATS:
        raise ValueError(f"{out}: the animation is written as {', '.join(FORMATS)}")
    plt = _plt()
    from matplotlib import animation

    t = ts["t"]
    idx = np.unique(np.linspace(0, len(t) - 1, min(frames, len(t))).round().astype(int))
    pos = np.column_stack([ts["x"], ts["y"], ts["z"]])
    des = np.column_stack([ts["x_d"], ts["y_d"], ts["z_d"]])
    span = max(np.ptp(np.vstack([pos, des]), axis=0).max(), 1e-6)
    arm = max(np.linalg.norm(rotors[:, :2], axis=1).max(), 1e-9)
    k = max(1.0, 0.04 * span / arm)  # enlargement so the vehicle shows at the path's scale
    body = rotors * k
    lo = np.vstack([pos, des]).min(axis=0) - 0.1 * span
    hi = np.vstack([pos, des]).max(axis=0) + 0.1 * span

    fig = plt.figure(figsize=(6.4, 5.6), dpi=DPI)
    ax = fig.add_subplot(projection="3d")
    ax.plot(*des.T, color="0.6", lw=1.0, ls="--", label="desired path")
    (trail,) = ax.plot([], [], [], color="tab:blue", lw=1.0, label="flown")
    (desired,) = ax.plot([], [], [], "o", color="tab:red", ms=5, label="desired point")
    arms = [ax.plot([], [], [], color="k", lw=1.5)[0] for _ in range(len(body))]
    (rot_pts,) = ax.plot([], [], [], "o", color="tab:orange", ms=4, label="rotors")
    axes = [ax.plot([], [], [], color=c, lw=2.0)[0] for c in ("tab:red", "tab:green", "tab:blue")]
    (wind,) = ax.plot([], [], [], color="tab:purple", lw=1.8, label="wind at the vehicle")
    clock = ax.text2D(0.02, 0.95, "", transform=ax.transAxes)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_zlim(lo[2], hi[2])
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_zlabel("z (m)")
    ax.set_title(f"{title}  (vehicle drawn x{k:.0f})" if k > 1.5 else title, fontsize=10)
    ax.legend(loc="upper right", fontsize=7)
    wscale = (
        0.15
        * span
        / max(1.0, float(np.nanmax(np.abs(ts["wind_speed"]))) if "wind_speed" in ts else 1.0)
    )

    def frame(j):
        i = idx[j]
        p = pos[i]
        R = _rot((ts["qw"][i], ts["qx"][i], ts["qy"][i], ts["qz"][i]))
        trail.set_data_3d(*pos[: i + 1].T)
        desired.set_data_3d([des[i, 0]], [des[i, 1]], [des[i, 2]])
        world = p + body @ R.T
        for a, r in zip(arms, world, strict=True):
            a.set_data_3d([p[0], r[0]], [p[1], r[1]], [p[2], r[2]])
        rot_pts.set_data_3d(*world.T)
        for m, a in enumerate(axes):
            tip = p + R[:, m] * arm * k * 1.3
            a.set_data_3d([p[0], tip[0]], [p[1], tip[1]], [p[2], tip[2]])
        w = R @ np.array([ts["wind_bx"][i], ts["wind_by"][i], ts["wind_bz"][i]]) * wscale
        wind.set_data_3d([p[0], p[0] + w[0]], [p[1], p[1] + w[1]], [p[2], p[2] + w[2]])
        clock.set_text(f"t = {t[i]:6.2f} s   |r - r_d| = {ts['pos_err'][i]:.2f} m")
        return [trail, desired, rot_pts, wind, clock, *arms, *axes]

    anim = animation.FuncAnimation(fig, frame, frames=len(idx), interval=1000 / fps, blit=False)
    out.parent.mkdir(parents=True, exist_ok=True)
    frame(len(idx) // 2)
    # every file under a temporary name first: a full disk leaves none truncated under its own
    write_atomic(  # a still
        frame_path(out),
        lambda tmp: fig.savefig(tmp, format="png", dpi=DPI, metadata={"Comment": SIGNATURE}),
    )
    # Animation.save draws every frame twice: after each update it calls draw_idle, which
    # a non-interactive canvas (Agg) carries out at once, and then the writer's savefig
    # draws the frame again; the second draw alone makes the file, so the first is skipped
    # (this figure is never shown): half the time, the same frames
    fig.canvas.draw_idle = lambda *args, **kwargs: None

    def write(tmp):
        if out.suffix.lower() == ".html":
            page = offline_buttons(anim.to_jshtml(fps=fps, default_mode="once"))
            tmp.write_text(f"<!-- {SIGNATURE} -->\n{page}")
        elif out.suffix.lower() == ".gif":
            anim.save(tmp, writer=_signed_gif(animation)(fps=fps), dpi=DPI)
        else:
            if not animation.writers.is_available("ffmpeg"):
                raise ValueError(f"{out}: MP4 needs ffmpeg; write .gif or .html instead")
            writer = animation.FFMpegWriter(fps=fps, metadata={"comment": SIGNATURE})
            anim.save(tmp, writer=writer, dpi=DPI)

    try:
        write_atomic(out, write)
    finally:
        plt.close(fig)
    return out


def _signed_gif(animation):
    """matplotlib's Pillow writer, with :data:`SIGNATURE` as the GIF's comment."""

    class SignedGif(animation.PillowWriter):
        def finish(self):
            if not hasattr(self, "_frames"):  # another matplotlib: its own (unsigned) file
                return super().finish()
            # matplotlib 3.11's PillowWriter.finish, with the comment
            self._frames[0].save(
                self.outfile,
                save_all=True,
                append_images=self._frames[1:],
                duration=int(1000 / self.fps),
                loop=0,
                comment=SIGNATURE.encode(),
            )

    return SignedGif
