"""Spring-mass animation: particles stay out of the head, springs keep their rest lengths, the
hair really moves, and GIF / MP4 files come out with every frame."""

import numpy as np
import pytest
from PIL import Image

from diffhair import build, template
from diffhair.model import particles_jit
from diffhair.animate import render_animation, simulate
from diffhair.cli import main
from diffhair.physics import MOTIONS

FRAMES = 24


@pytest.mark.parametrize("motion", MOTIONS)
def test_springs_keep_length_and_particles_stay_outside_the_head(motion):
    style = template("long")
    layout, hair, _ = build(style)
    rest = np.asarray(particles_jit(layout, hair).position)
    not_root = np.ones(layout.n_particles, bool)
    not_root[layout.first[layout.size > 0]] = False
    moved = 0.0
    radius = float(layout.head_radius)
    for parts, center, sim in simulate(style, motion, FRAMES):
        now, rest_len = sim.segment_lengths()
        real = rest_len > 1e-9
        assert np.abs(now[real] / rest_len[real] - 1.0).max() <= 0.02
        pos = np.asarray(parts.position)
        assert np.isfinite(pos).all() and np.isfinite(np.asarray(parts.normal)).all()
        dist = np.linalg.norm(pos[not_root] - center, axis=1)
        assert dist.min() >= radius * (1.0 - 1e-3), (motion, dist.min())
        # How far the hair moved relative to where the head carries its rest pose.
        carried = sim.pose.apply(rest, np.asarray(layout.head_center))
        moved = max(moved, float(np.abs(pos - carried).max()))
    assert moved > 0.05 * radius, f"{motion}: the hair does not move ({moved:.4f})"


def test_animate_writes_a_gif_and_an_mp4(tmp_path):
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    gif = tmp_path / "a.gif"
    assert main(["animate", str(style), "--out", str(gif), "--frames", "8", "--motion", "turn", "--size", "96"]) == 0
    with Image.open(gif) as im:
        assert im.n_frames == 8 and im.size == (96, 96)
        first = np.asarray(im.convert("RGB"), np.int32)
        im.seek(4)
        later = np.asarray(im.convert("RGB"), np.int32)
    assert (first != 255).any() and (np.abs(first - later).sum(-1) > 30).mean() > 0.01  # it moves
    info = render_animation(template("bob"), tmp_path / "a.mp4", frames=6, motion_name="wind", size=(96, 80))
    import imageio_ffmpeg

    n_frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "a.mp4"))
    assert info["frames"] == 6 and n_frames == 6 and abs(seconds - 6 / 24) < 0.05


def test_animate_bad_input_is_one_line_and_exit_2(tmp_path, capsys):
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    assert main(["animate", str(style), "--out", str(tmp_path / "a.avi")]) == 2
    assert main(["animate", str(style), "--out", str(tmp_path / "nowhere" / "a.gif")]) == 2
    assert main(["animate", str(style), "--out", str(tmp_path / "a.gif"), "--frames", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and all(line.startswith("diffhair: error: --") for line in err)


def test_the_command_line_offers_every_motion_the_physics_has():
    # cli.py spells the presets out so that `diffhair --help` need not import the physics.
    from diffhair import cli, physics

    assert cli.MOTIONS == physics.MOTIONS


def test_a_gif_too_large_for_memory_is_refused_before_rendering(tmp_path, capsys):
    style = tmp_path / "s.json"
    main(["templates", "--export", "bob", str(style)])
    out = tmp_path / "big.gif"
    assert main(["animate", str(style), "--out", str(out), "--frames", "2000", "--size", "4096"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "GiB of frames in memory" in err and ".mp4" in err
    assert list(tmp_path.iterdir()) == [style]


@pytest.mark.parametrize("suffix", [".gif", ".mp4"])
def test_an_interrupted_animation_leaves_no_file_and_no_encoder(tmp_path, monkeypatch, suffix):
    import diffhair.animate as animate

    real = animate.simulate
    started = []

    def stops_at_frame_3(*a, **k):
        for i, frame in enumerate(real(*a, **k)):
            if i == 3:
                raise KeyboardInterrupt
            yield frame

    popen = __import__("subprocess").Popen

    def spy(*a, **k):
        started.append(popen(*a, **k))
        return started[-1]

    monkeypatch.setattr(animate, "simulate", stops_at_frame_3)
    monkeypatch.setattr("subprocess.Popen", spy)
    with pytest.raises(KeyboardInterrupt):
        render_animation(template("bob"), tmp_path / f"a{suffix}", frames=8, size=(64, 64))
    assert list(tmp_path.iterdir()) == []
    encoders = [p for p in started if "rawvideo" in p.args]
    assert len(encoders) == (suffix == ".mp4")
    assert all(p.poll() is not None for p in encoders)  # ffmpeg was stopped, not left running
