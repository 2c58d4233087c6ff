"""The deforming lattice over time as a GIF or MP4 (``hexbem animate RESULTS.nc --out movie.gif``).

Each frame is :class:`hexbem.resultplots.LatticeView` at one output time: particles at rest position +
magnification · u (in ℓ, z down into the medium), elements coloured by their state then (stick grey,
slip orange, lock red), the time in the title in 1/ω0 and ms. The axis limits hold every frame, so the
lattice moves inside a still frame.

GIF frames are drawn by redrawing only the moving artists and written by Pillow (which comes with
matplotlib); MP4 by matplotlib's :class:`~matplotlib.animation.FFMpegWriter`, which needs an ffmpeg executable: on
``PATH``, or the one of the optional package ``imageio-ffmpeg``. Movies are written to a temporary file
in the target directory and renamed, so a reader never sees a half-written one.

>>> frame_indices(1001).size, frame_indices(1001)[[0, -1]].tolist()
(200, [0, 1000])
>>> frame_indices(5).tolist()
[0, 1, 2, 3, 4]
"""

from __future__ import annotations

import shutil
from pathlib import Path

import matplotlib
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from PIL import Image

from .atomic import atomic_path
from .case import CaseError
from .resultplots import LATTICE_COLOURS, LatticeView, default_magnification

#: Movie formats by file suffix.
FORMATS = (".gif", ".mp4")

#: Default largest number of frames: output times are subsampled evenly down to this.
MAX_FRAMES = 200

#: Frame width in inches and resolution (900 pixels); the height follows the lattice's aspect.
FRAME_WIDTH = 9.0
DPI = 100
#: Share of the frame width the lattice's axes take (the legend is to their right), and the height in
#: inches of the title, axis labels and the secondary axis.
AXES_WIDTH = 0.74
MARGIN_HEIGHT = 1.5


NO_DISPLACEMENT = ("the results have no displacement of every particle ([output] variables left it out), so "
                   "there is no lattice to animate")


class MovieError(ValueError):
    """A movie cannot be written as asked (format, ffmpeg); the message is one line saying what to do."""


def frame_indices(n_time: int, frames: int | None = None) -> np.ndarray:
    """Indices of the output times drawn: ``frames`` (default at most :data:`MAX_FRAMES`) spread evenly over
    0 … n_time − 1, first and last included, no index twice."""
    count = min(n_time, MAX_FRAMES if frames is None else int(frames))
    if count < 1:
        raise MovieError(f"a movie needs at least one frame, got frames = {frames}")
    return np.unique(np.round(np.linspace(0, n_time - 1, count)).astype(int))


def find_ffmpeg() -> str | None:
    """Path of an ffmpeg executable: on ``PATH``, else from ``imageio_ffmpeg`` if installed; None if neither."""
    path = shutil.which("ffmpeg")
    if path:
        return path
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:   # the package is installed without its binary
        return None


def check_movie_path(out) -> Path:
    """``out`` as a Path after checking its suffix (:data:`FORMATS`) and, for MP4, that ffmpeg exists;
    :class:`MovieError` (one line) otherwise. Nothing is written."""
    out = Path(out)
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise MovieError(f"{out}: unknown movie format {suffix or '(no suffix)'!r}; use {' or '.join(FORMATS)}")
    if suffix == ".mp4" and find_ffmpeg() is None:
        raise MovieError(f"{out}: MP4 needs ffmpeg, which was not found; install it (pip install imageio-ffmpeg, "
                         "or a system ffmpeg on PATH) or write a .gif")
    return out


def _palette() -> Image.Image:
    """A fixed 256-colour palette: white-to-colour ramps of every colour the lattice is drawn with. One
    palette for all frames keeps colours from flickering between frames, is 25× faster than an adaptive
    palette per frame and makes the GIF smaller."""
    from matplotlib.colors import to_rgb

    steps = 255 // len(LATTICE_COLOURS)
    ramps = [255 * (a + (1 - a) * np.array(to_rgb(c))) for c in LATTICE_COLOURS
             for a in np.linspace(0.0, 1.0, steps, endpoint=False)]
    colours = np.vstack(ramps + [[255.0, 255.0, 255.0]])
    image = Image.new("P", (1, 1))
    image.putpalette(np.round(colours).clip(0, 255).astype(np.uint8).ravel().tolist())
    return image


def _write_gif(frames, path, fps: float) -> None:
    """Write RGB ``frames`` (arrays) as a looping GIF with Pillow, each mapped onto the fixed :func:`_palette`
    (a GIF holds 256 colours anyway, and the quantised frames take a third of the memory of RGB ones)."""
    palette = _palette()
    images = [Image.fromarray(rgb).quantize(palette=palette, dither=Image.Dither.NONE) for rgb in frames]
    images[0].save(path, format="GIF", save_all=True, append_images=images[1:], duration=1000.0 / fps, loop=0)


def _mp4_writer(fps: float):
    """matplotlib's :class:`~matplotlib.animation.FFMpegWriter` (H.264) with the ffmpeg :func:`find_ffmpeg` gives."""
    from matplotlib.animation import FFMpegWriter

    matplotlib.rcParams["animation.ffmpeg_path"] = find_ffmpeg()
    return FFMpegWriter(fps=fps, codec="h264")


def _blitter(fig, view):
    """``draw(k)``: the frame of output time index ``k`` on the figure's Agg canvas. Everything but the moving
    artists (axes, ticks, labels, legend: most of the drawing time) is drawn once and restored per frame."""
    canvas = FigureCanvasAgg(fig)
    for artist in view.artists:
        artist.set_animated(True)
    canvas.draw()
    background = canvas.copy_from_bbox(fig.bbox)

    def draw(k):
        view.update(int(k))
        canvas.restore_region(background)
        for artist in view.artists:
            fig.draw_artist(artist)

    return draw


def _freeze_layout(fig, view, indices):
    """Size the frame to the lattice's aspect (even pixel counts, as H.264 needs), lay it out once with
    constrained layout and then fix it: a layout per frame would move the axes as the title changes."""
    (x0, x1), (z1, z0) = view.ax.get_xlim(), view.ax.get_ylim()
    height = FRAME_WIDTH * AXES_WIDTH * (z1 - z0) / (x1 - x0) + MARGIN_HEIGHT
    height = min(max(height, 3.0), 9.0)
    fig.set_size_inches(FRAME_WIDTH, 2 * round(height * DPI / 2) / DPI)
    fig.set_layout_engine("constrained")
    view.update(int(indices[-1]))
    fig.draw_without_rendering()
    fig.set_layout_engine("none")


def animate(ds, out, magnification: float | None = None, fps: float = 20, frames: int | None = None,
            progress=None) -> Path:
    """Write the deforming lattice of results Dataset ``ds`` to ``out`` (``.gif`` or ``.mp4``); returns the path.

    ``magnification`` multiplies the displacements (default
    :func:`hexbem.resultplots.default_magnification` over the frames); ``fps`` frames per second;
    ``frames`` the number of frames, evenly spaced over the output times (default: every output time, at
    most :data:`MAX_FRAMES`); ``progress(done, total)`` is called after each frame. :class:`MovieError` for
    an unknown suffix or an MP4 without ffmpeg, ValueError for a magnification or fps that is not > 0 or
    results without ``displacement``. Frames are 900 pixels wide, as high as the lattice's aspect needs.
    """
    out = check_movie_path(out)
    if "displacement" not in ds:
        raise ValueError(NO_DISPLACEMENT)
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps:g}")
    indices = frame_indices(ds.sizes["time"], frames)
    if magnification is None:
        magnification = default_magnification(ds, indices)
    elif not (np.isfinite(magnification) and magnification > 0):
        raise ValueError(f"magnification must be > 0, got {magnification:g}")
    fig = Figure(figsize=(FRAME_WIDTH, 4.0), dpi=DPI)   # the canvas's pixels are the frames' pixels
    view = LatticeView(fig.add_subplot(), ds, magnification, fixed_limits=indices)
    _freeze_layout(fig, view, indices)
    with atomic_path(out, out.suffix.lower()) as tmp:   # the writers choose the format by the suffix
        if out.suffix.lower() == ".gif":
            # Only the moving artists are redrawn per frame (_blitter), and Pillow writes the frames.
            draw = _blitter(fig, view)
            frames = []
            for done, k in enumerate(indices, start=1):
                draw(k)
                frames.append(np.asarray(fig.canvas.buffer_rgba())[..., :3].copy())
                if progress is not None:
                    progress(done, len(indices))
            _write_gif(frames, tmp, fps)
        else:
            FigureCanvasAgg(fig)
            writer = _mp4_writer(fps)
            with writer.saving(fig, tmp, dpi=DPI):
                for done, k in enumerate(indices, start=1):
                    view.update(int(k))
                    writer.grab_frame()
                    if progress is not None:
                        progress(done, len(indices))
    return out


# --- command line: hexbem animate ----------------------------------------------------------------------

def add_animate_parser(subparsers):
    """Add ``animate`` to an argparse subparsers object (``hexbem animate RESULTS.nc --out movie.gif``)."""
    p = subparsers.add_parser("animate", help="write a GIF or MP4 of the deforming lattice, elements coloured by "
                                              "state")
    p.add_argument("results", help="results file (netCDF) written by hexbem run")
    p.add_argument("--out", required=True, help="movie path: .gif, or .mp4 (needs ffmpeg)")
    p.add_argument("--magnification", type=float, metavar="X",
                   help="displacement magnification (default: the largest displacement drawn at about 0.3 ℓ, "
                        "at least 1)")
    p.add_argument("--fps", type=float, default=20, metavar="N", help="frames per second (default 20)")
    p.add_argument("--frames", type=int, metavar="N",
                   help=f"number of frames, evenly spaced over the output times (default at most {MAX_FRAMES})")
    p.add_argument("--quiet", action="store_true", help="no progress, print nothing on success")
    p.set_defaults(func=run_animate)
    return p


def run_animate(args) -> int:
    """Entry point of ``hexbem animate``: checks the arguments, the movie format and the output path before
    reading the file, then writes the movie with a progress display (a bar on a terminal, plain lines in a
    log, none with ``--quiet``: :mod:`hexbem.progress`) and prints ``wrote PATH`` (nothing with ``--quiet``)."""
    from .progress import Reporter, choose_mode
    from .results import check_writable
    from .resultplots import open_results

    if args.magnification is not None and not (np.isfinite(args.magnification) and args.magnification > 0):
        raise CaseError(f"--magnification must be > 0, got {args.magnification:g}")
    if not (np.isfinite(args.fps) and args.fps > 0):
        raise CaseError(f"--fps must be > 0, got {args.fps:g}")
    if args.frames is not None and args.frames < 1:
        raise CaseError(f"--frames must be >= 1, got {args.frames}")
    try:
        out = check_writable(check_movie_path(args.out), "--out", suffixes=FORMATS)
    except ValueError as exc:   # MovieError included
        raise CaseError(str(exc)) from None
    ds = open_results(args.results)
    if "displacement" not in ds:
        raise CaseError(f"{args.results}: {NO_DISPLACEMENT}")
    mode = choose_mode(args.quiet)
    bars = []

    def progress(done, total):
        if not bars:
            bars.append(Reporter(f"animate {Path(args.results).name}", total=total, unit="frame", mode=mode))
        bars[0].update(done)

    try:
        written = animate(ds, out, magnification=args.magnification, fps=args.fps, frames=args.frames,
                          progress=progress)
    finally:
        for bar in bars:
            bar.close()
    if not args.quiet:
        print(f"wrote {written}")
    return 0
