"""Figures: real images of the designed size, driven by the belief, deterministic, headless."""

from __future__ import annotations

import io
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from blindloc.belief.cell import step, uniform_prior
from blindloc.errors import InputError
from blindloc.geometry.cells import discretize
from blindloc.geometry.cspace import configuration_space
from blindloc.geometry.maps import parse_map
from blindloc.geometry.visibility import visibility_profiles
from blindloc.render import Frame, animate, distance_plot, figure_pixels, render

MAPS = Path(__file__).resolve().parent.parent / "maps"
HEADINGS = (-1.5708, 0.0)


@pytest.fixture(scope="module")
def lab():  # type: ignore[no-untyped-def]
    world = parse_map((MAPS / "lab.yaml").read_bytes(), "lab.yaml")
    cspace = configuration_space(world, 0.05)
    cells = discretize(cspace)
    profiles = visibility_profiles(cspace, cells)
    p = uniform_prior(cells)
    frames = [Frame(0, p, None)]
    for k, u in enumerate(HEADINGS, start=1):
        p = step(p, profiles, u, k, 0.01)
        frames.append(Frame(k, p, u))
    return world, cspace, cells, frames


def pixels(data: bytes) -> np.ndarray:
    with Image.open(io.BytesIO(data)) as im:
        return np.asarray(im.convert("RGB")).astype(int)


def coloured(rgb: np.ndarray) -> int:
    # Walls, text, background and empty cells are grey; band colours are saturated.
    return int(((rgb.max(axis=2) - rgb.min(axis=2)) > 60).sum())


def test_png_is_real_of_the_designed_size_and_needs_no_display(lab, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    world, cspace, cells, frames = lab
    data = render(world, cspace, cells, frames)
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG"
        assert im.size == figure_pixels(3, 100, title=False) == (1000, 300)  # (3*3+1, 3) in
        assert len(im.convert("RGB").getcolors(1 << 24) or []) > 1
    assert len(data) < 200_000
    assert figure_pixels(4, 100, title=True) == (1300, 350)
    assert figure_pixels(5, 72, title=True) == (936, 468)  # 2 rows: 13 x 6.5 in


def test_title_trajectories_and_a_second_row_give_the_formula_size(lab):
    world, cspace, cells, frames = lab
    paths = np.tile(cells.mid[:3, None, :], (1, len(frames), 1))
    data = render(world, cspace, cells, frames * 2, trajectories=paths, title="lab", dpi=50)
    with Image.open(io.BytesIO(data)) as im:
        assert im.size == figure_pixels(6, 50, title=True) == (650, 325)


def test_band_colour_follows_the_belief_and_png_is_deterministic(lab):
    world, cspace, cells, frames = lab
    spike = np.zeros(len(cells))
    spike[len(cells) // 3] = 1.0
    flat = render(world, cspace, cells, [Frame(0, uniform_prior(cells), None)])
    spread = render(world, cspace, cells, [Frame(0, frames[-1].belief, None)])
    peak = render(world, cspace, cells, [Frame(0, spike, None)])
    a, b = pixels(flat), pixels(peak)
    assert a.shape == b.shape and (a != b).any()
    # A spread belief puts many mid-scale (saturated) colours on the band; with all mass on
    # one cell, that cell is the darkest colour and the rest of the band the empty grey.
    assert coloured(b) < coloured(pixels(spread)) - 2000
    assert peak == render(world, cspace, cells, [Frame(0, spike.copy(), None)])


def test_svg_is_svg_and_deterministic(lab):
    world, cspace, cells, frames = lab
    data = render(world, cspace, cells, frames, fmt="svg", title="lab")
    assert data.lstrip().startswith((b"<?xml", b"<svg"))
    assert data == render(world, cspace, cells, frames, fmt="svg", title="lab")


def test_animate_gives_one_gif_frame_per_frame(lab):
    world, cspace, cells, frames = lab
    data = animate(world, cspace, cells, frames, frame_ms=300)
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "GIF"
        assert im.n_frames == len(frames)
        assert im.info["duration"] == 300
        assert im.size == figure_pixels(1, 80, title=False) == (320, 240)


def test_distance_plot_is_a_png(lab):
    _, _, cells, frames = lab
    p = frames[-1].belief
    d = np.linalg.norm(cells.mid - cells.mid[int(np.argmax(p))], axis=1)
    observed = np.abs(np.random.default_rng(0).normal(0.0, 0.04, 50))
    data = distance_plot(d, p, observed, 0.05, title="lab")
    with Image.open(io.BytesIO(data)) as im:
        assert im.format == "PNG" and im.size == (600, 350)
    assert distance_plot(d, p, np.array([]), 0.05, fmt="svg").lstrip().startswith(b"<?xml")


def test_bad_input_raises_input_error(lab):
    world, cspace, cells, frames = lab
    with pytest.raises(InputError, match="shape"):
        render(world, cspace, cells, [Frame(0, np.ones(len(cells) + 1), None)])
    with pytest.raises(InputError, match="no frames"):
        render(world, cspace, cells, [])
    with pytest.raises(InputError, match="format"):
        render(world, cspace, cells, frames, fmt="jpg")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="trajectories"):
        render(world, cspace, cells, frames, trajectories=np.zeros((2, 2, 2)))
    with pytest.raises(InputError, match="shape"):
        animate(world, cspace, cells, [Frame(0, np.ones(3), None)])
    with pytest.raises(InputError):
        distance_plot(np.ones(3), np.ones(4), np.ones(2), 0.05)


def test_rendering_never_imports_pyplot():
    # A fresh interpreter with no display and no backend chosen: the object API needs neither.
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "MPLBACKEND")}
    code = (
        "import sys\n"
        "from blindloc.geometry.maps import parse_map\n"
        "from blindloc.geometry.cspace import configuration_space\n"
        "from blindloc.geometry.cells import discretize\n"
        "from blindloc.belief.cell import uniform_prior\n"
        "from blindloc.render import Frame, render\n"
        f"w = parse_map(open({str(MAPS / 'square.yaml')!r}, 'rb').read(), 'square')\n"
        "cs = configuration_space(w, 0.1); c = discretize(cs)\n"
        "assert render(w, cs, c, [Frame(0, uniform_prior(c), None)]).startswith(b'\\x89PNG')\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], env=env, check=True, timeout=60)


def test_cli_dpi_sets_the_image_size_and_is_range_checked(tmp_path, monkeypatch, capsys):
    from blindloc.cli import main

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    lab_map = Path(__file__).resolve().parent.parent / "maps" / "lab.yaml"
    out = tmp_path / "lab.png"
    assert main(["render", str(lab_map), "--dpi", "50", "-o", str(out), "-q"]) == 0
    with Image.open(out) as image:
        assert image.size == figure_pixels(1, 50, True)
    assert main(["render", str(lab_map), "--dpi", "5", "-o", str(out)]) == 1
    assert "--dpi must lie in 20..600" in capsys.readouterr().err


def test_bands_thin_out_on_a_large_map():
    def dark_pixels(side: float) -> int:
        room = parse_map(f"outer: [[0, 0], [{side}, 0], [{side}, {side}], [0, {side}]]", "r")
        c = configuration_space(room, side / 100)
        cells = discretize(c)
        data = render(room, c, cells, [Frame(0, uniform_prior(cells), None)], dpi=100)
        with Image.open(io.BytesIO(data)) as image:
            rgb = np.asarray(image.convert("RGB")).astype(int)
        return int((rgb.sum(axis=2) < 150).sum())

    # Both rooms fill the panel alike; the building-sized one's band is a fraction as wide.
    small, large = dark_pixels(6.0), dark_pixels(60.0)
    assert 0 < large < 0.6 * small
