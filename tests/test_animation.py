"""Movies of the deforming lattice (hexbem.animation) from the tiny run of tests/test_resultplots.py."""

import argparse
import sys

import numpy as np
import pytest
from matplotlib.colors import to_rgb
from PIL import Image

from hexbem import animation as an
from hexbem.case import CaseError
from test_resultplots import ds, run  # noqa: F401  (the module's fixtures: one tiny run shared by both files)


@pytest.fixture
def no_ffmpeg(monkeypatch):
    monkeypatch.setattr(an, "find_ffmpeg", lambda: None)


def _parser():
    parser = argparse.ArgumentParser(prog="hexbem")
    an.add_animate_parser(parser.add_subparsers())
    return parser


def test_gif_has_the_frames_asked_for_and_reports_progress(ds, tmp_path):
    calls = []
    out = an.animate(ds, tmp_path / "movie.gif", magnification=2.0, fps=10, frames=5,
                     progress=lambda done, total: calls.append((done, total)))
    assert out == tmp_path / "movie.gif"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 5
        assert im.size[0] % 2 == 0 and im.size[1] % 2 == 0
        assert im.info["duration"] == 100   # 10 frames per second
    assert calls == [(k, 5) for k in range(1, 6)]
    assert [p.name for p in tmp_path.iterdir()] == ["movie.gif"]   # the temporary file was renamed


def test_gif_shows_locked_elements_in_red(ds, tmp_path):
    # A single frame at the output time with the most locked elements: the lock colour must be in it.
    k = int(np.argmax((ds.state.values == 2).sum(axis=1)))
    one = ds.isel(time=[k])
    with Image.open(an.animate(one, tmp_path / "one.gif", magnification=1.0)) as im:
        pixels = np.asarray(im.convert("RGB")).reshape(-1, 3).astype(int)
    red = np.round(255 * np.array(to_rgb("tab:red")))
    assert (np.abs(pixels - red).sum(axis=1) <= 6).sum() > 50


def test_default_frames_subsample_to_at_most_200():
    idx = an.frame_indices(1001)
    assert len(idx) == an.MAX_FRAMES and idx[0] == 0 and idx[-1] == 1000 and (np.diff(idx) > 0).all()
    assert an.frame_indices(101).tolist() == list(range(101))
    assert len(an.frame_indices(101, frames=500)) == 101
    with pytest.raises(an.MovieError, match="at least one frame"):
        an.frame_indices(10, frames=0)


def test_mp4_without_ffmpeg_says_how_to_get_it(ds, tmp_path, no_ffmpeg):
    with pytest.raises(an.MovieError) as info:
        an.animate(ds, tmp_path / "movie.mp4")
    message = str(info.value)
    assert "\n" not in message
    assert "ffmpeg" in message and "not found" in message and "pip install imageio-ffmpeg" in message
    assert ".gif" in message
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("name", ["movie.avi", "movie", "movie.png"])
def test_other_suffixes_are_refused_naming_gif_and_mp4(ds, tmp_path, name):
    with pytest.raises(an.MovieError, match=r"unknown movie format .*; use \.gif or \.mp4$"):
        an.animate(ds, tmp_path / name)
    assert list(tmp_path.iterdir()) == []


def test_find_ffmpeg_looks_on_path_then_in_imageio_ffmpeg(monkeypatch):
    monkeypatch.setattr(an.shutil, "which", lambda name: "/opt/bin/ffmpeg")
    assert an.find_ffmpeg() == "/opt/bin/ffmpeg"
    monkeypatch.setattr(an.shutil, "which", lambda name: None)
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)   # import fails
    assert an.find_ffmpeg() is None
    fake = type(sys)("imageio_ffmpeg")
    fake.get_ffmpeg_exe = lambda: "/site/imageio_ffmpeg/ffmpeg"
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", fake)
    assert an.find_ffmpeg() == "/site/imageio_ffmpeg/ffmpeg"


def test_a_failed_movie_leaves_no_file(ds, tmp_path):
    def fail(done, total):
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        an.animate(ds, tmp_path / "movie.gif", frames=4, progress=fail)
    assert list(tmp_path.iterdir()) == []


def test_cli_animate_quiet_prints_nothing(run, tmp_path, capsys):
    out = tmp_path / "sub" / "movie.gif"
    args = _parser().parse_args(["animate", str(run[1]), "--out", str(out), "--frames", "3", "--quiet"])
    assert args.func(args) == 0
    assert capsys.readouterr() == ("", "")
    with Image.open(out) as im:
        assert im.n_frames == 3


def test_cli_animate_reports_in_plain_lines_when_stderr_is_not_a_terminal(run, tmp_path, capsys):
    out = tmp_path / "movie.gif"
    args = _parser().parse_args(["animate", str(run[1]), "--out", str(out), "--frames", "3", "--fps", "5"])
    assert args.func(args) == 0
    captured = capsys.readouterr()
    assert captured.out == f"wrote {out}\n"
    assert "frame" in captured.err and "\r" not in captured.err and "\x1b" not in captured.err


@pytest.mark.parametrize("argv, message", [
    (["--out", "{tmp}/movie.mp4"], "MP4 needs ffmpeg, which was not found"),
    (["--out", "{tmp}/movie.webm"], "use .gif or .mp4"),
    (["--out", "{tmp}"], "use .gif or .mp4"),
    (["--out", "{tmp}/m.gif", "--fps", "0"], "--fps must be > 0"),
    (["--out", "{tmp}/m.gif", "--magnification", "-2"], "--magnification must be > 0"),
])
def test_cli_animate_checks_the_output_before_reading_the_results(tmp_path, no_ffmpeg, argv, message):
    # The results file does not exist: every one of these errors must come first.
    args = _parser().parse_args(["animate", str(tmp_path / "missing.nc")] + [a.format(tmp=tmp_path) for a in argv])
    with pytest.raises(CaseError, match=message):
        args.func(args)
    assert list(tmp_path.iterdir()) == []


def test_cli_animate_missing_results_is_a_case_error(tmp_path):
    args = _parser().parse_args(["animate", str(tmp_path / "missing.nc"), "--out", str(tmp_path / "m.gif")])
    with pytest.raises(CaseError, match="no such results file"):
        args.func(args)


def test_results_without_displacement_cannot_be_animated(ds, tmp_path):
    with pytest.raises(ValueError, match="no displacement of every particle"):
        an.animate(ds.drop_vars("displacement"), tmp_path / "m.gif")
    assert list(tmp_path.iterdir()) == []
