"""Animations of traces (lcons.plot.animate): files of the asked frame count, size and codec, frames that are the
still figure of their instant, links of a switching graph that come and go, every picture kind, one-line refusals,
and no file left by an interrupted write. Traces come from short runs of the shipped scenarios."""

import dataclasses
import shutil
import sys
from pathlib import Path

import imageio.v3 as iio
import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation, Slerp

from lcons.plot.animate import (
    Animation,
    AnimationError,
    Scene,
    animate_trace,
    figure_rgb,
    frame_times,
    inertia_box,
    still_figure,
)
from lcons.runner import run
from lcons.scenario import load_scenario
from lcons.trace import read_trace
from lcons.trace.variables import TIMELESS

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = ROOT / "configs"
FIXED = ["integrator.dt=0.01", "integrator.backend=numpy", "output.every=5"]  # records every 0.05 s
RUNS = {  # short runs of the shipped scenarios (about 0.1-0.5 s each)
    "obj2": (CONFIGS / "obj2.yaml", ["integrator.t_final=2", *FIXED]),
    "obj3": (CONFIGS / "obj3.yaml", ["integrator.t_final=2", *FIXED]),
    "se3-obj2": (CONFIGS / "se3-obj2.yaml", ["integrator.t_final=2", "integrator.rtol=1e-6"]),
    "se2-obj3": (CONFIGS / "se2-obj3.yaml", ["integrator.t_final=3", "integrator.rtol=1e-6"]),
    "so2-obj1": (CONFIGS / "so2-obj1.yaml", ["integrator.t_final=2"]),
    "switching-obj2": (CONFIGS / "switching-obj2.yaml", ["integrator.t_final=4.5", *FIXED]),
    "heisenberg": (ROOT / "docs" / "examples" / "heisenberg-obj1.yaml", ["integrator.t_final=0.5"]),
}
RN = """
name: r{d}
group: Rn
dimension: {d}
objective: 1
agents:
  count: 4
  inertia: {inertia}
  initial: {{random: {{seed: 3, max_position: 2.0, max_velocity: 0.5}}}}
graph: {{kind: path}}
controller: {{Kp: 1.0, KD: 2.0}}
integrator: {{method: rkmk4, dt: 0.01, t_final: 1.0}}
output: {{every: 5}}
"""


@pytest.fixture(scope="module")
def trace_of(tmp_path_factory):
    """``trace_of(name)``: the trace of a short run (RUNS, or ``r<d>``: R^d), run once per module."""
    cache = {}

    def make(name):
        if name not in cache:
            out = tmp_path_factory.mktemp(name)
            if name.startswith("r") and name[1:].isdigit():
                d = int(name[1:])
                path = out / f"{name}.yaml"
                path.write_text(RN.format(d=d, inertia=[1.0] * d))
                built = load_scenario(path)
            else:
                path, overrides = RUNS[name]
                built = load_scenario(path, overrides)
            run(built, out, str(path))
            cache[name] = read_trace(out / "trace.h5")
        return cache[name]

    return make


def times_of(trace, fps=5, frames=6):
    return frame_times(trace["time"][0], trace["time"][-1], fps, None, frames)


# -- timing and shapes: no trace needed ---------------------------------------------------------------


def test_frame_times_cover_the_run_by_default_and_frames_set_or_cap_the_count():
    default = frame_times(0.0, 20.0, fps=30)
    assert len(default) == 301 and default[-1] == 20.0  # the whole run in 10 s of video
    assert np.allclose(np.diff(default), 20.0 / 300)
    spread = frame_times(1.0, 3.0, fps=5, frames=6)  # frames without speed: spread over the run
    assert np.allclose(spread, np.linspace(1.0, 3.0, 6))
    capped = frame_times(0.0, 20.0, fps=10, speed=2.0, frames=4)  # with speed: frames caps the count
    assert np.allclose(capped, [0.0, 0.2, 0.4, 0.6])
    real_time = frame_times(0.0, 1.0, fps=10, speed=1.0)
    assert len(real_time) == 11 and real_time[-1] == 1.0
    assert len(frame_times(0.0, 1.0, fps=10, speed=0.3)) == 34  # 0 .. 0.99: the grid stops short of the end
    assert list(frame_times(2.0, 5.0, frames=1)) == [2.0]


def test_a_box_has_the_principal_moments_of_the_inertia():
    half_sides = np.array([0.5, 0.2, 0.35])
    a2, b2, c2 = half_sides ** 2
    Q = Rotation.random(random_state=7).as_matrix()
    J = Q @ np.diag([b2 + c2, a2 + c2, a2 + b2]) @ Q.T / 3.0  # a uniform box of unit mass, turned by Q
    half, axes = inertia_box(J)
    assert np.isclose(half.max(), 0.5)  # the largest side is 1
    assert np.allclose(axes.T @ axes, np.eye(3)) and np.isclose(np.linalg.det(axes), 1.0)
    h2 = half ** 2
    box = axes @ np.diag([h2[1] + h2[2], h2[0] + h2[2], h2[0] + h2[1]]) @ axes.T
    assert np.allclose(box / np.linalg.norm(box), J / np.linalg.norm(J))  # the same inertia, up to scale
    assert np.allclose(np.sort(half), np.sort(half_sides / half_sides.max() / 2))
    plate, _ = inertia_box(np.diag([1.0, 1.0, 2.0]))  # J3 = J1 + J2: no thickness, a plate all the same
    assert np.allclose(np.sort(plate), [0.04, 0.5, 0.5])


# -- files ----------------------------------------------------------------------------------------------


@pytest.mark.slow
def test_an_mp4_has_the_frames_size_and_codec_asked(trace_of, tmp_path):
    trace = trace_of("obj2")
    progress = []
    animation = animate_trace(trace, tmp_path / "obj2.mp4", fps=5, frames=6, on_frame=lambda k, n: progress.append((k, n)))
    assert animation == Animation(tmp_path / "obj2.mp4", frames=6, fps=5.0, width=800, height=600, format="mp4")
    assert progress == [(k, 6) for k in range(1, 7)]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["obj2.mp4"]  # the hidden partial file is gone
    (tmp_path / "probe").touch()
    assert (tmp_path / "obj2.mp4").stat().st_mode == (tmp_path / "probe").stat().st_mode  # as any new file: the umask's
    meta = iio.immeta(tmp_path / "obj2.mp4", plugin="FFMPEG")
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p") and meta["size"] == (800, 600)
    assert meta["fps"] == 5.0
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "obj2.mp4"))[0] == 6
    video = iio.imread(tmp_path / "obj2.mp4", plugin="FFMPEG")
    assert video.shape == (6, 600, 800, 3)
    # lossy (h264, chroma at half resolution): each frame is only near its still, and nearer than to another instant's
    times = times_of(trace)
    stills = [figure_rgb(still_figure(trace, t)).astype(float) for t in (times[0], times[-1])]
    assert np.abs(video[-1] - stills[1]).mean() < 0.5 * np.abs(video[-1] - stills[0]).mean()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["se3-obj2", "se2-obj3"])
def test_a_frame_is_the_still_figure_of_its_instant(trace_of, tmp_path, name):
    """Frames of one figure moved from instant to instant (trails, links, the ghost) against a figure drawn afresh
    at each: the same pixels. In the GIF, the frame is the still as Pillow quantizes it to 256 colours."""
    trace = trace_of(name)
    times = times_of(trace)
    animate_trace(trace, tmp_path / "a.gif", fps=5, frames=6)
    gif = iio.imread(tmp_path / "a.gif", index=None, plugin="pillow")
    assert gif.shape == (6, 600, 800, 3)
    frames = list(Scene(trace).frames(times))
    for k in (2, 5):
        still = figure_rgb(still_figure(trace, times[k]))
        # the same drawing code on the same artists' data: identical but for anti-aliasing round-off (none seen)
        assert np.abs(frames[k].astype(int) - still).mean() < 0.01
        # Pillow quantizes the frame and the still alike (median cut, 256 colours): only palette ties could differ
        quantized = np.asarray(Image.fromarray(still).quantize(256).convert("RGB"), dtype=int)
        assert np.abs(gif[k].astype(int) - quantized).mean() < 0.01
        assert np.abs(gif[k].astype(int) - still).mean() < 0.5  # what quantizing costs
    other = np.asarray(Image.fromarray(figure_rgb(still_figure(trace, times[1]))).quantize(256).convert("RGB"), dtype=int)
    assert np.abs(gif[2].astype(int) - other).mean() > 0.1  # another instant is another picture


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".mp4", ".gif"])
def test_an_interrupted_write_leaves_the_old_file_or_none(trace_of, tmp_path, suffix):
    trace = trace_of("obj2")

    def interrupt(k, total):
        if k == 3:
            raise KeyboardInterrupt

    for old in (None, b"the old animation"):
        out = tmp_path / ("old" if old else "none")
        out.mkdir()
        target = out / f"movie{suffix}"
        if old:
            target.write_bytes(old)
        with pytest.raises(KeyboardInterrupt):
            animate_trace(trace, target, fps=5, frames=6, on_frame=interrupt)
        assert [p.name for p in out.iterdir()] == ([target.name] if old else [])  # no hidden partial file either
        if old:
            assert target.read_bytes() == old


# -- what frames show -------------------------------------------------------------------------------------


def _pixel(scene, point):
    """The figure's pixel (row, column) where a 3-D data point is drawn."""
    from mpl_toolkits.mplot3d import proj3d

    x, y, _ = proj3d.proj_transform(*point, scene.axes.get_proj())
    column, row = scene.axes.transData.transform((x, y))
    return int(round(scene.height - row)), int(round(column))


@pytest.mark.slow
def test_a_switching_graphs_link_comes_and_goes_in_the_frames(trace_of):
    trace = trace_of("switching-obj2")
    links = trace["graph/schedule/links"].tolist()
    middle = links.index([1, 2])  # the link 2-3 of the scenario, down from 0.5 s to 4 s
    up = [(a, b) for k, a, b in zip(trace["graph/schedule/up_link"], trace["graph/schedule/up_from"],
                                    trace["graph/schedule/up_to"]) if k == middle]
    (first_from, first_to), (second_from, second_to) = sorted(up)
    instants = {"up": 0.5 * (first_from + first_to), "down": 0.5 * (first_to + second_from),
                "up again": 0.5 * (second_from + second_to)}
    scene = Scene(trace)
    midpoint = 0.5 * (scene.positions(0.0)[0][1] + scene.positions(0.0)[0][2])  # bodies turn in place
    drawn = {}
    for when, frame in zip(instants, scene.frames(instants.values())):
        row, column = _pixel(scene, midpoint)
        patch = frame[row - 2:row + 3, column - 2:column + 3].astype(int)
        drawn[when] = (len(scene.links.get_segments()), int(patch.min()))
    assert [n for n, _ in drawn.values()] == [3, 2, 3]  # of the path 1-2-3-4
    assert drawn["up"][1] < 200 and drawn["up again"][1] < 200  # a grey line through the middle of the gap
    assert drawn["down"][1] == 255  # nothing there: white
    # every record, the last included, draws as many links as the trace says were up there
    for t, active in zip(trace["time"][::10].tolist() + [trace["time"][-1]],
                         trace["metrics/active_edges"][::10].tolist() + [trace["metrics/active_edges"][-1]]):
        assert len(scene.up_links(t)) == active, t


@pytest.mark.slow
@pytest.mark.parametrize("name, space, rotation, placed", [
    ("obj2", 3, 3, False), ("obj3", 3, 3, False), ("se3-obj2", 3, 3, True), ("se2-obj3", 2, 2, True),
    ("so2-obj1", 2, 2, False), ("r1", 2, 0, True), ("r2", 2, 0, True), ("r3", 3, 0, True),
])
def test_every_picture_kind_renders(trace_of, name, space, rotation, placed):
    trace = trace_of(name)
    scene = Scene(trace)
    assert (scene.picture.space, scene.picture.rotation, scene.picture.placed) == (space, rotation, placed)
    k = len(trace["time"]) // 2
    t = trace["time"][k]
    frame = scene.render(t)
    assert frame.shape == (600, 800, 3) and frame.dtype == np.uint8
    assert (frame.min(axis=2) < 128).mean() > 0.002  # something drawn, not a blank figure
    bodies, reference = scene.positions(t)
    g = trace["agents/g"][k]
    if placed:  # at the recorded positions
        position = trace["agents/position"][k] if "agents/position" in trace else g[:, :-1, -1]
        assert np.allclose(bodies[:, :position.shape[1]], position, atol=1e-12)
        assert len(scene.trails.get_segments()) > 0
    else:  # turning in place, apart
        assert np.array_equal(bodies, scene.positions(trace["time"][0])[0])
        gaps = np.linalg.norm(bodies[:, None] - bodies[None], axis=-1)[np.triu_indices(len(bodies), 1)]
        assert gaps.min() >= 2.0 * scene.size
    if rotation:  # turned as recorded, the reference (a ghost among the bodies) too
        drawn, drawn_reference = scene.rotations(t)
        assert np.array_equal(drawn, g[:, :rotation, :rotation])
        faces = 6 if rotation == 3 else 1
        assert len(scene.bodies.get_paths()) == faces * (len(g) + ("reference/g" in trace))
        if "reference/g" in trace:
            assert np.array_equal(drawn_reference, trace["reference/g"][k][:rotation, :rotation])
    assert (reference is not None) == ("reference/g" in trace)


@pytest.mark.slow
def test_states_between_records_follow_the_geodesic(trace_of):
    crossings = 0
    for name in ("obj2", "so2-obj1", "se3-obj2", "se2-obj3"):
        trace = trace_of(name)
        scene = Scene(trace)
        t, g = trace["time"], trace["agents/g"]
        # planar: also where a heading crosses +-180 deg (the shorter arc is not the difference of the angles)
        crossing = np.flatnonzero(np.any(np.abs(np.diff(trace["agents/heading_deg"], axis=0)) > 180, axis=1)) \
            if "agents/heading_deg" in trace else []
        crossings += len(crossing)
        for k in (0, len(t) // 2, len(t) - 2, *crossing):
            for s in (0.25, 0.5):
                when = t[k] + s * (t[k + 1] - t[k])
                drawn, _ = scene.rotations(when)
                for i in range(g.shape[1]):
                    R = np.zeros((2, 3, 3))
                    if "agents/heading_deg" in trace:  # planar: as rotations about z, so the shorter arc is Slerp's
                        R[:, :2, :2], R[:, 2, 2] = g[k:k + 2, i, :2, :2], 1.0
                    else:
                        R = g[k:k + 2, i, :3, :3]
                    expected = Slerp(t[k:k + 2], Rotation.from_matrix(R))(when).as_matrix()
                    assert np.allclose(drawn[i], expected[:drawn.shape[-1], :drawn.shape[-1]], atol=1e-9), (name, k, i)
                if "agents/position" in trace:
                    p = trace["agents/position"]
                    assert np.allclose(scene.positions(when)[0], p[k] + s * (p[k + 1] - p[k]), atol=1e-12)
    assert crossings > 0  # se2-obj3's robot 4 turns through 180 deg early on


@pytest.mark.slow
def test_boxes_follow_the_angular_inertia(trace_of):
    J = np.array([0.23, 0.28, 0.35])  # configs/obj2.yaml and se3-obj2.yaml (the latter with 2 kg: a mass block first)
    half = np.sqrt(J.sum() - 2 * J)
    for name in ("obj2", "se3-obj2"):
        scene = Scene(trace_of(name))
        for shape in scene.shapes:
            sides = np.ptp(shape, axis=0)  # principal axes are the body axes: J is diagonal
            assert np.allclose(sides, scene.size * half / half.max()), name


@pytest.mark.slow
def test_sparse_records_are_said_once(trace_of, tmp_path):
    trace = trace_of("obj2")  # records every 0.05 s
    said = []
    animate_trace(trace, tmp_path / "a.gif", fps=25, speed=1.0, frames=2, notify=said.append)  # 4 cs: exact in a GIF
    assert said == ["records every 0.05 s are sparser than the 25 fps frames (0.04 s of run each): "
                    "frames between records are interpolated along geodesics"]
    said.clear()
    animate_trace(trace, tmp_path / "a.gif", fps=5, frames=2, notify=said.append)  # 2 s of run between frames
    assert said == []


@pytest.mark.slow
def test_the_bodies_come_from_the_scenario_without_running_its_code(tmp_path, monkeypatch):
    marker = tmp_path / "imported"
    law = (ROOT / "docs" / "examples" / "mylaws.py").read_text()
    (tmp_path / "animlaws.py").write_text(f"open({str(marker)!r}, 'w').close()\n" + law)  # says when it is imported
    path = tmp_path / "s.yaml"
    path.write_text((CONFIGS / "obj1.yaml").read_text())
    built = load_scenario(path, ['controller.law={python: "animlaws:Damped"}', "integrator.t_final=0.5", *FIXED])
    run(built, tmp_path / "out", str(path))
    trace = read_trace(tmp_path / "out" / "trace.h5")
    marker.unlink()
    monkeypatch.delitem(sys.modules, "animlaws", raising=False)  # as in a new process
    said = []
    sides = np.ptp(Scene(trace, notify=said.append).shapes[0], axis=0)
    assert said == [] and not marker.exists()  # the law's code was not run to draw its bodies
    J = np.array([0.23, 0.28, 0.35])  # obj1.yaml's: a box of these principal moments, largest side one body size
    half = np.sqrt(J.sum() - 2 * J)
    np.testing.assert_allclose(sides / sides.max(), half / half.max(), rtol=1e-12)


@pytest.mark.slow
def test_a_scenario_that_cannot_be_read_is_drawn_with_equal_cubes(trace_of):
    trace = dataclasses.replace(trace_of("obj2"))
    trace.attrs = {**trace.attrs, "config": "name: [unclosed\n"}  # a record from a newer or a broken writer
    said = []
    scene = Scene(trace, notify=said.append)
    assert len(said) == 1 and said[0].startswith("cannot rebuild the scenario (") and "syntax error" in said[0]
    assert said[0].endswith("): bodies drawn as equal cubes") and "\n" not in said[0]
    for shape in scene.shapes:
        assert np.allclose(np.ptp(shape, axis=0), scene.size)
    assert scene.render(1.0).shape == (600, 800, 3)


# -- refusals -------------------------------------------------------------------------------------------


def _one_line(excinfo, *fragments):
    message = str(excinfo.value)
    assert "\n" not in message and message == message.strip(), message
    for fragment in fragments:
        assert fragment in message, message


@pytest.mark.slow
def test_bad_requests_are_one_line_and_write_nothing(trace_of, tmp_path):
    trace = trace_of("obj2")
    out = tmp_path / "out"
    out.mkdir()
    for target, options, fragments in [
        ("a.avi", {}, ["a.avi: cannot write .avi", ".mp4, .gif"]),
        ("a", {}, ["cannot write a file without a suffix"]),
        ("a.mp4", {"fps": 0}, ["fps must be positive, got 0"]),
        ("a.mp4", {"fps": float("nan")}, ["fps must be positive"]),
        ("a.gif", {"fps": "fast"}, ["fps must be a number, got 'fast'"]),
        ("a.mp4", {"speed": -1.0}, ["speed must be positive, got -1.0"]),
        ("a.mp4", {"frames": 0}, ["frames must be a positive whole number, got 0"]),
        ("a.mp4", {"frames": 2.5}, ["frames must be a positive whole number, got 2.5"]),
        ("missing/a.mp4", {}, ["no such directory"]),
    ]:
        with pytest.raises(AnimationError) as excinfo:
            animate_trace(trace, out / target, **options)
        _one_line(excinfo, *fragments)
    one_record = dataclasses.replace(trace, datasets={k: v if k in TIMELESS else v[:1] for k, v in trace.datasets.items()})
    with pytest.raises(AnimationError) as excinfo:
        animate_trace(one_record, out / "a.mp4")
    _one_line(excinfo, "1 record over no time: nothing to animate")
    with pytest.raises(AnimationError) as excinfo:
        still_figure(trace, 2.5)
    _one_line(excinfo, "t = 2.5 s is outside the run (0 to 2 s)")
    assert list(out.iterdir()) == []


@pytest.mark.slow
def test_a_group_without_a_picture_is_refused_in_one_line(trace_of, tmp_path):
    for name, fragment in [("heisenberg", "group H3 has no picture: its elements are neither rotations nor positions"),
                           ("r4", "group R4: points in 4 dimensions have no picture (at most 3)")]:
        with pytest.raises(AnimationError) as excinfo:
            animate_trace(trace_of(name), tmp_path / "a.mp4")
        _one_line(excinfo, fragment)
    assert list(tmp_path.iterdir()) == []


# -- the command ------------------------------------------------------------------------------------


def _cli(*args):
    from typer.testing import CliRunner

    from lcons.cli import app

    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.mark.slow
def test_lcons_animate_writes_beside_the_trace_and_says_what_it_wrote(trace_of, tmp_path):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(trace_of("obj3").path, run_dir / "trace.h5")
    result = _cli("animate", run_dir, "--frames", 4, "--fps", 8)
    assert result.exit_code == 0, result.stderr
    assert result.stdout.strip() == f"{run_dir / 'animation.mp4'}: 4 frames, 800 x 600, 8 fps (mp4)"
    assert imageio_ffmpeg.count_frames_and_secs(str(run_dir / "animation.mp4"))[0] == 4
    gif = tmp_path / "out.gif"
    assert _cli("animate", run_dir / "trace.h5", "-o", gif, "--speed", 1, "--frames", 3).exit_code == 0
    assert iio.improps(gif, index=None).shape[0] == 3


@pytest.mark.slow
@pytest.mark.parametrize("args, message", [
    (["--fps", "0"], "fps must be positive, got 0.0"),
    (["-o", "x.avi"], "x.avi: cannot write .avi: the suffix chooses the format, one of .mp4, .gif"),
    (["--member", "3"], "{run}: --member is for a sweep directory"),
    (["--speed", "1e-12"], "60,000,000,000,061 frames (2 s of run at 1e-12 s per second of video, 30 fps): more than "
                           "100,000; raise --speed, lower --fps or give --frames"),
    (["--speed", "1e-300"], "over 10^15 frames (2 s of run at 1e-300 s per second of video, 30 fps): more than 100,000"),
    (["--fps", "1e6"], "MP4 plays 0.1 to 240 frames per second, not 1e+06"),
    (["--fps", "1e-9"], "MP4 plays 0.1 to 240 frames per second, not 1e-09"),
    (["--fps", "60", "-o", "x.gif"], "GIF plays 0.1 to 50 frames per second, not 60"),
    (["--speed", "0.03", "-o", "x.gif"], "2,223 frames: more than a GIF may hold (2,000, each kept in memory"),
])
def test_lcons_animate_refuses_in_one_line_and_writes_nothing(trace_of, tmp_path, args, message):
    run_dir = tmp_path / "run"
    run_dir.mkdir()
    shutil.copy(trace_of("obj3").path, run_dir / "trace.h5")
    result = _cli("animate", run_dir, *[a.replace("x.", str(tmp_path / "x.")) for a in args])
    assert result.exit_code == 2, result.stderr
    error = result.stderr.strip().splitlines()[-1]  # a GIF's rate notice may come first
    assert error.replace(str(tmp_path / "x."), "x.").startswith(message.format(run=run_dir)), error
    assert "internal error" not in result.stderr
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["run", "trace.h5"]


def test_a_foreign_file_is_not_animated(tmp_path):
    foreign = tmp_path / "trace.h5"
    foreign.write_bytes(b"\x89HDF\r\n\x1a\n" + b"\0" * 64)
    result = _cli("animate", tmp_path)
    assert result.exit_code == 2 and result.stderr.count("\n") == 1
    assert "not an lcons trace" in result.stderr or "not a readable HDF5 trace" in result.stderr


@pytest.mark.slow
def test_a_gif_is_written_at_the_rate_it_plays(trace_of, tmp_path):
    notes = []
    done = animate_trace(trace_of("obj2"), tmp_path / "a.gif", fps=30, frames=4, notify=notes.append)
    assert done.fps == pytest.approx(100 / 3, rel=1e-15)  # 3 cs a frame
    assert notes[0] == "GIF frames last whole hundredths of a second: 30 fps is written as 33.33 fps"
    with Image.open(tmp_path / "a.gif") as im:
        assert im.info["duration"] == 30
    at_rate = animate_trace(trace_of("obj2"), tmp_path / "b.gif", fps=25, speed=0.5, frames=3)
    assert at_rate.fps == 25  # 4 cs: exact


@pytest.mark.slow
def test_lcons_animate_of_a_sweep_takes_a_kept_members_trace(trace_of, tmp_path):
    sweep = tmp_path / "sweep"
    (sweep / "traces").mkdir(parents=True)
    (sweep / "sweep.yaml").write_text("sweep: {name: s}\n")
    for member in (2, 5):
        (sweep / "traces" / f"member-{member:07d}").mkdir()
        shutil.copy(trace_of("obj2").path, sweep / "traces" / f"member-{member:07d}" / "trace.h5")
    first = _cli("animate", sweep, "--frames", 2, "-o", tmp_path / "first.gif")
    assert first.exit_code == 0, first.stderr
    chosen = _cli("animate", sweep, "--member", 5, "--frames", 2)
    assert chosen.exit_code == 0 and (sweep / "traces" / "member-0000005" / "animation.mp4").is_file()
    missing = _cli("animate", sweep, "--member", 3)
    assert missing.exit_code == 2
    assert missing.stderr.strip() == f"{sweep}: member 3 has no kept trace; 2 members have one: 2, 5"
    empty = tmp_path / "empty"
    (empty / "traces").mkdir(parents=True)
    (empty / "sweep.yaml").write_text("sweep: {name: e}\n")
    assert "the sweep kept no traces" in _cli("animate", empty).stderr
