"""Watching the front (e2m2/eval/render.py): frames that show something, GIFs that read back,
per-step preferences that reach the policy in order, and a command line that checks every
flag before it loads or writes anything.

Tests that draw need a headless OpenGL backend (EGL or OSMesa); without one they are skipped
with the line that installs it, except in CI (``CI`` set), where a missing backend is a
failure: that is how CI proves rendering works.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

import e2m2.learn.policy as trained
from e2m2.eval import render
from e2m2.launch.cli import main
from e2m2.preferences import PreferenceError

REPO = Path(__file__).resolve().parent.parent
CHEETAH = REPO / "results" / "precision" / "fp32" / "HalfCheetah-2x3" / "e2m2" / "seed0"


def in_ci() -> bool:
    return os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="module")
def backend() -> str:
    problem = render.backend_problem()
    if problem is not None:
        if in_ci():
            pytest.fail(f"{problem}; CI must install the OpenGL packages", pytrace=False)
        pytest.skip(problem)
    return render.gl_backend()


@pytest.fixture(scope="module")
def cheetah_episode(backend) -> render.RenderedEpisode:
    """16 steps of the shipped HalfCheetah policy running (w = [0.99, 0.01]), a frame every
    4th step: 5 frames."""
    return trained.render_trained_episode(CHEETAH, [0.99, 0.01], max_steps=16, frame_every=4)


def _moving_square(t: int = 12, h: int = 48, w: int = 64) -> np.ndarray:
    """Frames that all differ (a square walking over a gradient): Pillow keeps every one."""
    frames = np.zeros((t, h, w, 3), dtype=np.uint8)
    frames[..., 2] = np.linspace(0, 255, w, dtype=np.uint8)[None, None, :]
    for k in range(t):
        frames[k, 10:30, 3 * k: 3 * k + 20, 0] = 255
    return frames


# --- frames ---------------------------------------------------------------------------------
def test_rendered_frames_of_a_shipped_run_are_not_blank_and_show_motion(cheetah_episode):
    ep = cheetah_episode
    assert ep.frames.shape == (5, render.HEIGHT, render.WIDTH, 3) and ep.frames.dtype == np.uint8
    for frame in ep.frames:
        stats = render.frame_statistics(frame)
        # real frames: std about 57, over 1,000 colours; a blank one fails both by far
        assert stats["std"] > 4 * render.MIN_FRAME_STD, stats
        assert stats["distinct_colors"] > 20 * render.MIN_FRAME_COLORS, stats
        assert not render.is_blank(frame)
    moved = np.abs(ep.frames[0].astype(int) - ep.frames[-1].astype(int)).sum(axis=2) > 30
    assert moved.mean() > 0.01  # the legs (and the floor under the tracking camera) moved
    assert ep.steps == 16 and not ep.terminated and np.isfinite(ep.returns).all()
    assert ep.objective_names == ("speed", "efficiency") and ep.returns[1] < 0
    np.testing.assert_array_equal(ep.preferences, np.tile([0.99, 0.01], (16, 1)))


def test_blank_frames_are_detected():
    black = np.zeros((120, 160, 3), dtype=np.uint8)
    grey = np.full((120, 160, 3), 128, dtype=np.uint8)
    few = black.copy()  # a few bright specks: high std, but a dead context's handful of colours
    specks = few[::7, ::5]  # a view: 10 grey levels on one pixel in 35
    levels = (np.arange(specks.shape[0] * specks.shape[1]) % 10 + 1) * 25
    specks[:] = levels.reshape(specks.shape[:2])[..., None]
    for frame in (black, grey, few):
        assert render.is_blank(frame), render.frame_statistics(frame)
    assert render.frame_statistics(black) == {"std": 0.0, "distinct_colors": 1, "mean": 0.0}
    assert render.frame_statistics(few)["std"] > render.MIN_FRAME_STD  # caught by colours
    noise = np.random.default_rng(0).integers(0, 256, (120, 160, 3), dtype=np.uint8)
    assert not render.is_blank(noise)
    with pytest.raises(ValueError, match=r"\[H, W, 3\]"):
        render.frame_statistics(black[..., 0])


# --- GIFs -----------------------------------------------------------------------------------
def test_gif_round_trips_atomically(tmp_path):
    frames = _moving_square()
    path = render.write_gif(frames, tmp_path / "gifs" / "moving.gif", fps=20)
    back = iio.imread(path, index=None)
    assert back.shape[:3] == frames.shape[:3] and back.shape[3] in (3, 4)
    assert iio.immeta(path)["duration"] == 50 and iio.immeta(path)["loop"] == 0
    assert np.abs(back[..., :3].astype(int) - frames.astype(int)).mean() < 8  # 32 colours
    assert sorted(p.name for p in path.parent.iterdir()) == ["moving.gif"]  # no temporaries
    before = path.read_bytes()
    with pytest.raises(ValueError, match="uint8"):
        render.write_gif(frames.astype(np.float32), path)
    with pytest.raises(ValueError, match="fps=0"):
        render.write_gif(frames, path, fps=0)
    assert path.read_bytes() == before


def test_rendered_gif_reads_back_every_frame(cheetah_episode, tmp_path):
    ep = cheetah_episode
    path = render.write_gif(ep.frames, tmp_path / "cheetah.gif", ep.fps)
    back = iio.imread(path, index=None)
    assert back.shape[:3] == ep.frames.shape[:3]
    assert not any(render.is_blank(f[..., :3]) for f in back)  # 32 colours still show it
    assert path.stat().st_size < 60_000  # 5 frames at 240x180


# --- preferences reach the policy -----------------------------------------------------------
class RecordingPolicy:
    """Zero torques; remembers every (obs, w) it is called with."""

    def __init__(self) -> None:
        self.calls: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, obs: np.ndarray, w: np.ndarray) -> np.ndarray:
        self.calls.append((obs.copy(), w.copy()))
        return np.zeros((obs.shape[0], obs.shape[1], 3))


class Shift:
    """A preference-shift schedule as e2m2.preferences builds them: ``at(steps) -> [T, d]``."""

    def at(self, steps):
        w0 = np.where(np.asarray(steps) < 3, 0.9, 0.2)
        return np.stack([w0, 1.0 - w0], axis=1)


def test_per_step_preferences_reach_the_policy_in_order():
    drawn = []

    def fake_renderer(data):  # no OpenGL: one frame per call, stamped with the step
        drawn.append(data.time)
        return np.full((8, 8, 3), len(drawn), dtype=np.uint8)

    schedule = np.stack([np.linspace(0.9, 0.1, 7), np.linspace(0.1, 0.9, 7)], axis=1)
    policy = RecordingPolicy()
    ep = render.render_policy("HalfCheetah-2x3", policy, schedule, seed=5, frame_every=2,
                              renderer=fake_renderer)
    seen = np.concatenate([w for _, w in policy.calls])
    np.testing.assert_array_equal(seen, schedule)  # one call per step, in order, [1, d]
    assert all(w.shape == (1, 2) for _, w in policy.calls)
    np.testing.assert_array_equal(ep.preferences, schedule)
    assert ep.steps == 7 and len(ep.frames) == 1 + 4  # start, steps 2, 4, 6 and the last
    assert drawn == sorted(drawn) and drawn[0] == 0.0

    # the observations are the batched stepper's (training's and the sweep's), same seed
    from e2m2.envs import make_batched

    env = make_batched("HalfCheetah-2x3", 1, autoreset=False)
    obs, _ = env.reset(seed=[5])
    np.testing.assert_array_equal(policy.calls[0][0], obs)
    after_one_step = env.step(np.zeros((1, env.n_agents, env.action_dim)))[0]
    np.testing.assert_array_equal(policy.calls[1][0], after_one_step)

    # a schedule object, cut to max_steps
    policy = RecordingPolicy()
    render.render_policy("HalfCheetah-2x3", policy, Shift(), max_steps=5,
                         renderer=fake_renderer)
    np.testing.assert_array_equal(np.concatenate([w for _, w in policy.calls])[:, 0],
                                  [0.9, 0.9, 0.9, 0.2, 0.2])


def test_preference_schedules_are_checked():
    np.testing.assert_array_equal(render.preference_schedule([0.3, 0.7], 2, 4),
                                  np.tile([0.3, 0.7], (4, 1)))
    assert len(render.preference_schedule([0.3, 0.7], 2)) == render.DEFAULT_STEPS
    schedule = np.tile([0.5, 0.5], (6, 1))
    assert len(render.preference_schedule(schedule, 2, 4)) == 4
    with pytest.raises(PreferenceError, match="only 6 steps"):
        render.preference_schedule(schedule, 2, 7)
    bad = schedule.copy()
    bad[3] = [0.5, 0.6]
    with pytest.raises(PreferenceError, match="preference 3"):
        render.preference_schedule(bad, 2)
    with pytest.raises(PreferenceError, match="max_steps=0"):
        render.preference_schedule([0.5, 0.5], 2, 0)
    np.testing.assert_array_equal(render.parse_preferences("0.99,0.01; 0.5,0.5", 2),
                                  [[0.99, 0.01], [0.5, 0.5]])
    for text in ("", "a,b", "0.9,0.2", "0.5,0.25,0.25"):
        with pytest.raises(PreferenceError, match="--preferences="):
            render.parse_preferences(text, 2)
    assert render.gif_stem([0.99, 0.01]) == "front_w0.99"
    assert render.gif_stem([0.2, 0.3, 0.5]) == "front_w0.2_0.3_0.5"


# --- the front ------------------------------------------------------------------------------
def test_render_front_writes_a_gif_and_a_sidecar_per_preference(backend, tmp_path):
    written = trained.render_trained_front(CHEETAH, tmp_path / "gifs",
                                           [[0.99, 0.01], [0.01, 0.99]], steps=6, width=96,
                                           height=72, frame_every=3)
    names = sorted(p.name for p in (tmp_path / "gifs").iterdir())
    assert names == ["front_w0.01.gif", "front_w0.01.json", "front_w0.99.gif",
                     "front_w0.99.json"]
    for gif, w in zip(written, ([0.99, 0.01], [0.01, 0.99]), strict=True):
        sidecar = json.loads(Path(gif["path"]).with_suffix(".json").read_text())
        assert sidecar["preference"] == w and sidecar["steps"] == 6 and sidecar["frames"] == 3
        assert set(sidecar["returns"]) == {"speed", "efficiency"}
        assert (sidecar["env"], sidecar["method"], sidecar["episode_seed"]) == (
            "HalfCheetah-2x3", "e2m2", 1_000_000)
        assert iio.imread(gif["path"], index=None).shape[:3] == (3, 72, 96)
    assert not (CHEETAH / render.GIF_DIR).exists()


def test_render_shift_follows_the_schedule_into_one_gif(backend, tmp_path):
    """One episode whose w switches at step 4 of 8: the sidecar names the schedule and its
    segments, the policy saw (0.9, 0.1) before the switch and (0.1, 0.9) from it on."""
    gif = trained.render_trained_shift(CHEETAH, "0.9,0.1@0;0.1,0.9@4", tmp_path / "gifs",
                                       steps=8, width=96, height=72, frame_every=2)
    sidecar = json.loads((tmp_path / "gifs" / "shift.json").read_text())
    assert gif["path"] == str(tmp_path / "gifs" / "shift.gif")
    assert sidecar["schedule"] == "0.9,0.1@0;0.1,0.9@4" and sidecar["switch_steps"] == [4]
    assert sidecar["segments"] == [
        {"preference": [0.9, 0.1], "from_step": 0, "in_force_from_step": 0},
        {"preference": [0.1, 0.9], "from_step": 4, "in_force_from_step": 4}]
    assert (sidecar["steps"], sidecar["frames"]) == (8, 5)  # the start, then every 2nd step
    assert iio.imread(gif["path"], index=None).shape[1:3] == (72, 96)
    episode = trained.render_trained_episode(CHEETAH, render.preference_schedule(
        np.repeat([[0.9, 0.1], [0.1, 0.9]], 4, axis=0), 2), max_steps=8, frame_every=8)
    np.testing.assert_allclose(list(sidecar["returns"].values()), episode.returns)
    with pytest.raises(PreferenceError, match="the switch at step 4 would not be rendered"):
        trained.render_trained_shift(CHEETAH, "0.9,0.1@0;0.1,0.9@4", tmp_path / "late",
                                     steps=4)
    assert not (tmp_path / "late").exists()


# --- the OpenGL backend ---------------------------------------------------------------------
def test_backend_choice_respects_the_user_and_falls_back(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    works = {"egl": "EGL_NOT_INITIALIZED", "osmesa": None, "glfw": "no DISPLAY"}
    probed = []
    monkeypatch.setattr(render, "_probe", lambda b: probed.append(b) or works[b])
    assert render.gl_backend() == "osmesa" and probed == ["egl", "osmesa"]
    assert os.environ["MUJOCO_GL"] == "osmesa" and os.environ["PYOPENGL_PLATFORM"] == "osmesa"

    works["osmesa"] = "libOSMesa.so not found"
    monkeypatch.delenv("MUJOCO_GL")
    with pytest.raises(render.RenderBackendError) as info:
        render.gl_backend()
    message = str(info.value)
    assert "\n" not in message and message.startswith(render.INSTALL_HINT)
    assert "apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri" in message
    assert "libosmesa6" in message and "MUJOCO_GL=egl: EGL_NOT_INITIALIZED" in message
    assert render.backend_problem() == message

    probed.clear()
    monkeypatch.setenv("MUJOCO_GL", "glfw")  # the user's choice is the only one tried
    with pytest.raises(render.RenderBackendError, match="MUJOCO_GL=glfw: no DISPLAY"):
        render.gl_backend()
    assert probed == ["glfw"]
    for value, message in (("disable", "turns MuJoCo rendering off"),
                           ("vulkan", "not a backend MuJoCo knows")):
        monkeypatch.setenv("MUJOCO_GL", value)
        with pytest.raises(render.RenderBackendError, match=message):
            render.gl_backend()


# --- the command line -----------------------------------------------------------------------
@pytest.fixture
def no_work(monkeypatch):
    """Loading a policy, choosing a backend or rendering fails: the checks come first."""
    def refuse(*args, **kwargs):
        raise AssertionError("work started although a value is wrong")

    monkeypatch.setattr(trained, "render_trained_front", refuse)
    monkeypatch.setattr(trained, "render_trained_shift", refuse)
    monkeypatch.setattr(render, "gl_backend", refuse)
    monkeypatch.setattr(trained, "load_policy", refuse)


def _fake_run(folder: Path, env: str | None = None, policy: bool = True) -> Path:
    folder.mkdir(parents=True)
    config = json.loads((CHEETAH / "config.json").read_text())
    if env is not None:
        config["config"]["env"] = env
    (folder / "config.json").write_text(json.dumps(config))
    shutil.copy(CHEETAH / "run.json", folder / "run.json")
    if policy:
        (folder / "policy.pt").write_bytes(b"")
    return folder


def test_render_command_checks_every_flag_before_any_work(no_work, tmp_path, capsys):
    out = tmp_path / "out"
    (tmp_path / "a_file").write_text("")
    no_policy = _fake_run(tmp_path / "no_policy", policy=False)
    analytic = _fake_run(tmp_path / "analytic", env="Analytic-2")
    run = ["--run-dir", str(CHEETAH), "--out", str(out)]
    cases = [
        (["--run-dir", str(tmp_path / "nope")], "is not a complete run with its policy: no such"),
        (["--run-dir", str(no_policy)], "it has no policy.pt"),
        (["--run-dir", str(analytic)], "Analytic-2 is not a MuJoCo robot"),
        ([*run, "--preferences", "0.9,0.2"], "its weights sum to 1.1"),
        ([*run, "--preferences", "fast;slow"], "--preferences='fast;slow' is not allowed"),
        ([*run, "--preferences", "0.5,0.25,0.25"], "it has 3 weight(s)"),
        ([*run, "--steps", "0"], "--steps=0 is not allowed"),
        ([*run, "--steps", "many"], "argument --steps: invalid int value"),
        ([*run, "--fps", "0"], "--fps=0 is not allowed: an integer in [1, 50]"),
        ([*run, "--fps", "60"], "--fps=60 is not allowed"),
        ([*run, "--every", "0"], "--every=0 is not allowed"),
        ([*run, "--size", "240by180"], "--size='240by180' is not allowed"),
        ([*run, "--seed", "-1"], "--seed=-1 is not allowed"),
        ([*run, "--shift", "0.9,0.1@0;0.1,0.9@150", "--preferences", "0.5,0.5"],
         "--shift and --preferences are not allowed together"),
        ([*run, "--shift", "0.9,0.1@0;0.1,0.9@150", "--steps", "100"],
         "the switch at step 150 would not be rendered"),
        ([*run, "--shift", "0.9,0.1@0"], "--shift='0.9,0.1@0' is not allowed"),
        ([*run, "--shift", "0.9,0.1@0;0.1,0.9@1000"], "past the episode's last step 999"),
        (["--run-dir", str(CHEETAH), "--out", str(tmp_path / "a_file")], "it is a file"),
    ]
    for argv, message in cases:
        try:
            code = main(["render", *argv])
        except SystemExit as exit_:  # argparse's own usage errors
            code = exit_.code
        err = capsys.readouterr().err
        assert code == 2 and err.startswith("error: ") and err.count("\n") == 1, (argv, err)
        assert message in err, (argv, err)
    assert not out.exists() and not (CHEETAH / render.GIF_DIR).exists()
    assert not (no_policy / render.GIF_DIR).exists() and not (analytic / render.GIF_DIR).exists()


def test_render_command_without_a_backend_says_what_to_install(monkeypatch, tmp_path, capsys):
    def missing():
        raise render.RenderBackendError(render.INSTALL_HINT)

    monkeypatch.setattr(render, "gl_backend", missing)
    monkeypatch.setattr(trained, "render_trained_front", lambda *a, **k: pytest.fail("rendered"))
    code = main(["render", "--run-dir", str(CHEETAH), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert code == 1 and err == f"error: {render.INSTALL_HINT}\n"
    assert not (tmp_path / "out").exists()


# --- the notebook ---------------------------------------------------------------------------
def test_notebook_gifs_print_one_line_where_there_is_nothing_to_render(monkeypatch, tmp_path,
                                                                       capsys):
    from e2m2.launch import notebook_support

    monkeypatch.setattr(trained, "render_trained_front", lambda *a, **k: pytest.fail("rendered"))
    assert notebook_support.render_front_gifs(CHEETAH, 0) == []
    assert capsys.readouterr().out == "render_steps=0: no GIFs rendered\n"
    with pytest.raises(notebook_support.ConfigError, match="render_steps='-3' is not allowed"):
        notebook_support.render_front_gifs(CHEETAH, "-3")
    analytic = _fake_run(tmp_path / "analytic", env="Analytic-2")
    assert notebook_support.render_front_gifs(analytic, 10) == []
    assert "Analytic-2 is not a MuJoCo robot" in capsys.readouterr().out
    no_policy = _fake_run(tmp_path / "no_policy", policy=False)
    assert notebook_support.render_front_gifs(no_policy, 10) == []
    assert "retrain the run here to render it" in capsys.readouterr().out
    monkeypatch.setattr(render, "backend_problem", lambda: render.INSTALL_HINT)
    assert notebook_support.render_front_gifs(CHEETAH, "10") == []
    assert capsys.readouterr().out == render.INSTALL_HINT + "\n"
    assert not any((p / render.GIF_DIR).exists() for p in (CHEETAH, analytic, no_policy))


def test_render_command_leaves_a_runs_stored_gifs_and_renders_into_the_readers_copy(
        backend, tmp_path, monkeypatch, capsys):
    import shutil

    from e2m2.runs import READER_DIR_VARIABLE

    run = tmp_path / "seed0"
    shutil.copytree(CHEETAH, run, ignore=shutil.ignore_patterns("gifs"))
    stored = run / render.GIF_DIR / "front_w0.99.gif"
    stored.parent.mkdir()
    stored.write_bytes(b"GIF89a stored")  # what the run ships
    monkeypatch.setenv(READER_DIR_VARIABLE, str(tmp_path / "reader"))
    code = main(["render", "--run-dir", str(run), "--preferences", "0.99,0.01", "--steps", "4",
                 "--every", "2"])
    assert code == 0 and stored.read_bytes() == b"GIF89a stored"
    [copy] = (tmp_path / "reader").rglob("front_w0.99.gif")
    assert copy.stat().st_size > 100 and "holds these GIFs already" in capsys.readouterr().out
