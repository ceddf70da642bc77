"""Clips rendered offscreen (bfr_qp.harness.animation) in spawned workers under MUJOCO_GL=egl."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from bfr_qp.exceptions import InvalidParameterError, UnknownNameError
from bfr_qp.harness.animation import (
    ClipOptions,
    clips_markdown,
    render_report_clips,
    sample_indices,
)
from bfr_qp.harness.cli import main
from bfr_qp.harness.view import record_run


@pytest.fixture(scope="module")
def runs():
    recorded = record_run("panda_spray", ["classic", "bfr-qp"], duration=0.4)
    return {"panda_spray": {m: r.trajectory for m, r in recorded.items()}}


def test_sample_indices_and_options():
    assert sample_indices(101, 5).tolist() == [0, 25, 50, 75, 100]
    assert sample_indices(3, 12).tolist() == [0, 1, 2]
    with pytest.raises(InvalidParameterError, match="frames must be an integer >= 1"):
        ClipOptions(frames=0)
    with pytest.raises(UnknownNameError, match="unknown clip format 'avi'"):
        ClipOptions(format="avi")


@pytest.mark.parametrize("fmt", ["mp4"])  # GIF: test_compare_renders_clips_unless_no_video
def test_side_by_side_clip(runs, tmp_path, fmt):
    options = ClipOptions(frames=4, width=96, height=64, format=fmt)
    clips = render_report_clips(runs, ["panda_spray"], tmp_path, options, jobs=1)
    assert clips == {"panda_spray": f"clips/panda_spray.{fmt}"}
    frames = iio.imread(tmp_path / clips["panda_spray"], index=None)
    assert frames.shape[0] == 4
    assert frames.shape[1:3] == (64, 2 * 96)  # two methods side by side
    panels = frames[..., :3].astype(int)
    # the arm moves: first and last frames differ in both panels
    assert np.abs(panels[0] - panels[-1]).sum() > 0
    if fmt == "mp4":
        poster = iio.imread(tmp_path / "clips" / "panda_spray.png")
        assert poster.shape == (64, 192, 3)
        assert clips_markdown(clips, "panda_spray")[0].startswith("[![panda_spray")
    else:
        assert clips_markdown(clips, "panda_spray")[0] == (
            "![panda_spray: the methods side by side, region A drawn](clips/panda_spray.gif)"
        )
    assert clips_markdown(clips, "other") == []


def test_compare_renders_clips_unless_no_video(tmp_path):
    args = ["compare", "--scenarios", "planar3_polish", "--methods", "classic", "bfr-analytic"]
    args += ["--duration", "0.2", "--quiet"]
    assert main([*args, "--output", str(tmp_path / "a")]) == 0
    frames = iio.imread(tmp_path / "a" / "clips" / "planar3_polish.gif", index=None)
    assert np.abs(frames[0].astype(int) - frames[-1].astype(int)).sum() > 0
    assert frames.shape[0] == ClipOptions().frames
    assert frames.shape[2] == 2 * ClipOptions().width
    report = (tmp_path / "a" / "report.md").read_text(encoding="utf-8")
    embed = "![planar3_polish: the methods side by side, region A drawn](clips/planar3_polish.gif)"
    assert report.count(embed) == 1
    # the clip sits in its scenario's section, before the tables
    section = report.index("## planar3_polish:")
    assert section < report.index(embed) < report.index("| method | worst bound ratio", section)
    assert main([*args, "--no-video", "--output", str(tmp_path / "b")]) == 0
    assert not (tmp_path / "b" / "clips").exists()
    report = (tmp_path / "b" / "report.md").read_text(encoding="utf-8")
    assert "clips/" not in report
    assert "made with `--no-video` or `--no-plots`). `make report`" in report


def test_clips_draw_the_mesh_skin(runs, tmp_path):
    """With bfr_qp[models] the Panda's clip shows its meshes; skin=False the capsules."""
    from bfr_qp.harness.animation import _drawn_model
    from bfr_qp.harness.scenarios import load_scenario

    scenario = load_scenario("panda_spray")
    assert _drawn_model(scenario, True).nmesh > 0
    assert _drawn_model(scenario, False).nmesh == 0
    assert _drawn_model(load_scenario("planar3_polish"), True).nmesh == 0  # no skin
    one = {"panda_spray": {"bfr-qp": runs["panda_spray"]["bfr-qp"]}}
    images = []
    for skin in (True, False):
        options = ClipOptions(frames=2, width=96, height=64, skin=skin)
        clips = render_report_clips(one, ["panda_spray"], tmp_path / str(skin), options)
        images.append(iio.imread(tmp_path / str(skin) / clips["panda_spray"], index=None))
    assert images[0].shape == images[1].shape
    assert np.abs(images[0].astype(int) - images[1].astype(int)).sum() > 0


def test_compare_without_imageio_warns_and_succeeds(tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "imageio" else real(name, *a)
    )
    args = ["compare", "--scenarios", "planar3_polish", "--methods", "classic"]
    assert main([*args, "--duration", "0.1", "--quiet", "--output", str(tmp_path)]) == 0
    assert "no clips: they need imageio" in capsys.readouterr().err
    assert (tmp_path / "report.md").is_file() and not (tmp_path / "clips").exists()
