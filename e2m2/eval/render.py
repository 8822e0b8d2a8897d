"""Watch the front: headless rendered rollouts of a trained policy, written as small GIFs.

``render_front(env, policy, out_dir)`` rolls any policy out deterministically at both ends of
the front and in the middle (:data:`FRONT_PREFERENCES`) and writes ``front_w0.99.gif`` (and
``front_w0.99.json``, the preference and returns) per preference into ``out_dir``;
``render_policy`` gives one episode's frames, under one preference or a per-step schedule, and
``render_shift`` one episode whose preference switches. The module works on policy callables;
a trained run folder's entry points (its ``policy.pt`` loaded, ``<run_dir>/gifs/`` by default)
are :func:`e2m2.learn.policy.render_trained_front` and its siblings.

The rollout is the batched stepper with one copy, i.e. exactly the observations (padded per
agent), physics and episode start of training and :mod:`e2m2.eval.sweep` (``tests/test_envs.py``
shows they equal MaMuJoCo's ParallelEnv's); frames are drawn from its ``MjData``.

**OpenGL backend.** MuJoCo picks its GL backend from ``MUJOCO_GL`` once, when ``mujoco`` is
first imported (``mujoco.rendering.classic.gl_context``); setting the variable later does not
change what ``mujoco.Renderer`` uses (checked: with ``MUJOCO_GL`` unset at import, a later
``MUJOCO_GL=egl`` still gives GLFW, which fails without a display). mujoco is often imported
before anything renders (a notebook's sweep cell, any use of the batched stepper), so
:class:`FrameRenderer` creates the GL context of the chosen backend itself
(``mujoco.egl.GLContext`` / ``mujoco.osmesa.GLContext``), whatever was bound at import, and
:func:`gl_backend` also sets ``MUJOCO_GL`` for code that imports mujoco afterwards. The choice
respects a user's ``MUJOCO_GL``; unset, it is ``egl``, else ``osmesa``, each proved by creating
a context in a subprocess (a failed EGL attempt in this process would pin PyOpenGL's platform
and rule out the OSMesa fallback; a broken driver can crash). No backend: one line,
:data:`INSTALL_HINT`, says what to install.

**Size.** Frames are 240x180 RGB, one every 2nd environment step (0.1 s of robot time for
the MuJoCo robots' dt = 0.05 s), played at 20 fps (2x real time), with one shared 32-colour
palette. The checkered floor sliding under the tracking camera is most of the bytes:
HalfCheetah-2x3 running at w = [0.99, 0.01] gives about 85 kB per GIF second (200 steps:
101 frames, 5 s, 433 kB; 300 steps: 7.5 s, about 650 kB); an Ant walking slowly about half
that. 160x120 is about 55 % of the bytes, 64 colours about 12 % more.
"""

from __future__ import annotations

import contextlib
import importlib
import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from e2m2.envs import get_scenario
from e2m2.eval.rollout import lockstep_rollout
from e2m2.io import atomic_write_bytes, atomic_write_json
from e2m2.preferences import (
    PreferenceError,
    PreferenceSchedule,
    validate_preference,
    validate_preferences,
)

INSTALL_HINT = ("no headless OpenGL for MuJoCo rendering: apt-get install libegl1 libegl-mesa0 "
                "libgl1-mesa-dri (EGL, MUJOCO_GL=egl) or libosmesa6 (MUJOCO_GL=osmesa)")
"""The one line a missing backend raises (and the notebook prints, and tests skip with)."""
FRONT_PREFERENCES = ((0.99, 0.01), (0.5, 0.5), (0.01, 0.99))
"""Both ends of the paper's sweep and its middle."""
GIF_DIR = "gifs"
"""Where a trained run's GIFs go by default: ``<run_dir>/gifs/``."""
DEFAULT_STEPS = 300
"""Environment steps rendered when neither ``max_steps`` nor a schedule says otherwise."""
WIDTH, HEIGHT, FPS, FRAME_EVERY, COLORS = 240, 180, 20, 2, 32
"""Default frame size, GIF playback rate, steps per frame and palette (module docstring)."""
MIN_FRAME_STD = 5.0
"""A frame whose pixel standard deviation (0-255 scale, over all pixels and channels) is at
most this is blank. Real frames of Ant/HalfCheetah at 240x180: about 57."""
MIN_FRAME_COLORS = 16
"""A frame with at most this many distinct RGB colours is blank. Real frames: over 1,000 as
rendered (a frame read back from a 32-colour GIF: 29 to 32); an all-black or single-colour frame
has 1; a frame read from a GL context freed too early showed 11."""

SHADOW_SIZE = 1024
"""Shadow map size (Gymnasium's robots ask for 4096): on software OpenGL (Mesa's llvmpipe
behind EGL without a GPU) a 240x180 Ant frame takes about 50 ms instead of 200, and at GIF
size the shadows look the same."""

_BACKEND_MODULES = {"egl": "mujoco.egl", "osmesa": "mujoco.osmesa", "glfw": "mujoco.glfw",
                    "glx": "mujoco.glfw", "enable": "mujoco.glfw", "enabled": "mujoco.glfw",
                    "on": "mujoco.glfw", "true": "mujoco.glfw", "1": "mujoco.glfw"}
_HEADLESS = ("egl", "osmesa")
_PROBE = """
import importlib, os, sys
backend, module = sys.argv[1], sys.argv[2]
os.environ["MUJOCO_GL"] = backend
context = importlib.import_module(module).GLContext(16, 16)
context.make_current()
import mujoco
model = mujoco.MjModel.from_xml_string("<mujoco/>")
mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100).free()
context.free()
"""
_probed: dict[str, str | None] = {}  # backend -> why it failed (None: it works)


class RenderBackendError(RuntimeError):
    """No OpenGL backend can render here; the message is one line naming what to install."""


# --- the OpenGL backend ------------------------------------------------------------------------
def _probe(backend: str) -> str | None:
    """Why ``backend`` cannot create a GL context (None: it can), from a subprocess, once."""
    if backend not in _probed:
        env = {**os.environ, "MUJOCO_GL": backend}
        if backend in _HEADLESS and not env.get("PYOPENGL_PLATFORM"):
            env["PYOPENGL_PLATFORM"] = backend  # as mujoco.egl/osmesa set it in this process
        try:
            done = subprocess.run([sys.executable, "-c", _PROBE, backend,
                                   _BACKEND_MODULES[backend]], env=env, capture_output=True,
                                  text=True, timeout=120, check=False)
        except (OSError, subprocess.TimeoutExpired) as err:
            _probed[backend] = f"{type(err).__name__}: {err}"
        else:
            lines = [line for line in done.stderr.splitlines() if line.strip()]
            _probed[backend] = None if done.returncode == 0 else (
                lines[-1].strip() if lines else f"exit code {done.returncode}")[:160]
    return _probed[backend]


def gl_backend() -> str:
    """The ``MUJOCO_GL`` backend to render with: the user's, else ``egl``, else ``osmesa``;
    sets ``MUJOCO_GL`` (and, for EGL/OSMesa, ``PYOPENGL_PLATFORM``) when they are unset.

    Raises:
        RenderBackendError: no backend can create a GL context (:data:`INSTALL_HINT`, with
            what failed), or ``MUJOCO_GL`` is set to something MuJoCo cannot render with.
    """
    user = os.environ.get("MUJOCO_GL", "").strip().lower()
    if user in ("disable", "disabled", "off", "false", "0"):
        raise RenderBackendError(f"MUJOCO_GL={user} turns MuJoCo rendering off: unset it (or "
                                 "set egl or osmesa) to render")
    if user and user not in _BACKEND_MODULES:
        raise RenderBackendError(f"MUJOCO_GL={user!r} is not a backend MuJoCo knows here: "
                                 f"one of egl, osmesa, glfw")
    failures = []
    for backend in (user,) if user else _HEADLESS:
        why = _probe(backend)
        if why is None:
            if not user:
                os.environ["MUJOCO_GL"] = backend
            if backend in _HEADLESS:
                os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
        failures.append(f"MUJOCO_GL={backend}: {why}")
    raise RenderBackendError(f"{INSTALL_HINT} ({'; '.join(failures)})")


def backend_problem() -> str | None:
    """The one-line reason rendering cannot work here, or None when :func:`gl_backend` works."""
    try:
        gl_backend()
    except RenderBackendError as err:
        return str(err)
    return None


# --- frames ------------------------------------------------------------------------------------
def tracking_camera(model: Any, body: str | int = 1, distance: float = 4.0,
                    elevation: float = -15.0, azimuth: float = 90.0):
    """A ``mujoco.MjvCamera`` of type TRACKING that follows ``body`` (default body 1, the
    torso) from the side; for robots whose model has no ``track`` camera."""
    import mujoco

    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = model.body(body).id
    camera.distance, camera.elevation, camera.azimuth = distance, elevation, azimuth
    return camera


def _camera(model: Any, camera: Any):
    """``camera`` as an ``MjvCamera``: None -> the model's ``track`` camera (Gymnasium's robots
    define one that follows the centre of mass from the side) or :func:`tracking_camera`; a
    name or id -> that fixed model camera; an ``MjvCamera`` as given."""
    import mujoco

    if isinstance(camera, mujoco.MjvCamera):
        return camera
    if camera is None:
        names = {model.camera(i).name for i in range(model.ncam)}
        if "track" not in names:
            return tracking_camera(model)
        camera = "track"
    try:
        camera_id = model.camera(camera).id
    except (KeyError, IndexError, TypeError):
        names = [model.camera(i).name for i in range(model.ncam)]
        raise ValueError(f"camera={camera!r} is not allowed: None, an MjvCamera, or one of the "
                         f"model's cameras {names} (by name or id)") from None
    fixed = mujoco.MjvCamera()
    fixed.type = mujoco.mjtCamera.mjCAMERA_FIXED
    fixed.fixedcamid = camera_id
    return fixed


class FrameRenderer:
    """Offscreen RGB frames of one ``MjModel``: ``renderer(data) -> [H, W, 3] uint8``.

    Owns its GL context, created from the module of :func:`gl_backend`'s backend rather than
    through ``mujoco.Renderer`` (which uses the backend bound when mujoco was imported; see
    the module docstring). Keep a reference while rendering: the context dies with it.
    """

    def __init__(self, model: Any, width: int = WIDTH, height: int = HEIGHT,
                 camera: Any = None) -> None:
        backend = gl_backend()
        import mujoco

        self.backend, self.width, self.height = backend, int(width), int(height)
        # the offscreen buffer is sized by the model's visual options (a private env's model)
        vis = model.vis.global_
        vis.offwidth, vis.offheight = max(vis.offwidth, self.width), max(vis.offheight,
                                                                         self.height)
        quality = model.vis.quality
        quality.shadowsize = min(quality.shadowsize, SHADOW_SIZE)
        self.model = model
        self.camera = _camera(model, camera)
        self._context = None
        try:  # e.g. PyOpenGL already loaded here for another platform
            module = importlib.import_module(_BACKEND_MODULES[backend])
            self._context = module.GLContext(self.width, self.height)
            self._context.make_current()
        except Exception as err:  # noqa: BLE001 - one line naming the backend and the cause
            reason = " ".join(f"{type(err).__name__}: {err}".split())[:160]
            raise RenderBackendError(f"MUJOCO_GL={backend} cannot create a GL context in this "
                                     f"process ({reason}); {INSTALL_HINT}") from None
        self._scene = mujoco.MjvScene(model, maxgeom=10_000)
        self._mjr = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._mjr)
        self._option, self._perturb = mujoco.MjvOption(), mujoco.MjvPerturb()
        self._viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._pixels = np.empty((self.height, self.width, 3), dtype=np.uint8)

    def __call__(self, data: Any) -> np.ndarray:
        import mujoco

        self._context.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, self._perturb, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._mjr)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._mjr)
        return np.flipud(self._pixels).copy()  # OpenGL's rows run bottom-up

    def close(self) -> None:
        """Free the MuJoCo render context (with its GL context current), then the GL one."""
        if getattr(self, "_context", None) is None:
            return
        with contextlib.suppress(Exception):
            self._context.make_current()
            self._mjr.free()
        with contextlib.suppress(Exception):
            self._context.free()
        self._context = None

    def __enter__(self) -> FrameRenderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        self.close()


def frame_statistics(frame: np.ndarray) -> dict[str, float]:
    """``std`` (pixel standard deviation, 0-255), ``distinct_colors`` and ``mean`` of an RGB
    frame ``[H, W, 3]``: what :func:`is_blank` judges."""
    frame = np.asarray(frame)
    if frame.ndim != 3 or frame.shape[2] != 3:
        raise ValueError(f"a frame is [H, W, 3]; got shape {frame.shape}")
    pixels = frame.reshape(-1, 3).astype(np.uint32)
    packed = (pixels[:, 0] << 16) | (pixels[:, 1] << 8) | pixels[:, 2]
    return {"std": float(frame.std()), "distinct_colors": int(len(np.unique(packed))),
            "mean": float(frame.mean())}


def is_blank(frame: np.ndarray) -> bool:
    """True when a frame shows nothing: pixel std <= :data:`MIN_FRAME_STD` or at most
    :data:`MIN_FRAME_COLORS` colours (a dead GL context, an unlit or empty scene)."""
    stats = frame_statistics(frame)
    return stats["std"] <= MIN_FRAME_STD or stats["distinct_colors"] <= MIN_FRAME_COLORS


# --- GIFs --------------------------------------------------------------------------------------
def _check_frames(frames: Any) -> np.ndarray:
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or len(frames) == 0 or frames.dtype != np.uint8:
        raise ValueError(f"frames must be a non-empty uint8 array [T, H, W, 3]; got "
                         f"{frames.dtype} {frames.shape}")
    return frames


def _shared_palette(frames: np.ndarray, colors: int) -> np.ndarray:
    """Every frame mapped to one palette of ``colors`` (fast octree over up to 8 frames, no
    dithering): LZW compresses flat colours well, one palette does not flicker, and the octree
    keeps the robot's few pixels in colour where median cut turns them grey."""
    from PIL import Image

    sample = np.linspace(0, len(frames) - 1, min(8, len(frames))).astype(int)
    palette = Image.fromarray(np.concatenate(frames[sample], axis=0)).quantize(
        colors=colors, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE)
    return np.stack([np.asarray(Image.fromarray(f).quantize(
        palette=palette, dither=Image.Dither.NONE).convert("RGB")) for f in frames])


def write_gif(frames: Any, path: str | os.PathLike, fps: int = FPS,
              colors: int = COLORS) -> Path:
    """Write ``frames`` ``[T, H, W, 3]`` uint8 as a looping GIF at ``fps``, atomically
    (:func:`e2m2.io.atomic_write`: a temporary file in the same folder, then ``os.replace``).

    GIF delays are whole hundredths of a second, so fps that divide 100 (10, 20, 25, 50) play
    exactly. Consecutive identical frames are merged by Pillow into one longer frame (a robot
    standing still reads back as fewer frames, same duration). Returns ``path``.
    """
    frames = _check_frames(frames)
    if not (isinstance(fps, int | np.integer) and 1 <= fps <= 50):
        raise ValueError(f"fps={fps!r} is not allowed: an integer in [1, 50] (GIF delays are "
                         "hundredths of a second)")
    if not (isinstance(colors, int | np.integer) and 2 <= colors <= 256):
        raise ValueError(f"colors={colors!r} is not allowed: an integer in [2, 256]")
    import imageio.v3 as iio

    data = iio.imwrite("<bytes>", _shared_palette(frames, int(colors)), extension=".gif",
                       duration=1000.0 / fps, loop=0)
    path = Path(path)
    atomic_write_bytes(path, data)
    return path


# --- rollouts ----------------------------------------------------------------------------------
@dataclass
class RenderedEpisode:
    """One rendered, deterministic episode (at most the steps asked for)."""

    frames: np.ndarray
    """``[T, H, W, 3]`` uint8: the start, then every ``frame_every``-th step and the last."""
    returns: np.ndarray
    """Undiscounted vector return over the steps taken, ``(d,)``."""
    preferences: np.ndarray
    """The preference of every step taken, ``[steps, d]``, in order."""
    objective_names: tuple[str, ...]
    steps: int
    """Environment steps taken (fewer than asked when the episode ended)."""
    terminated: bool
    """Whether the episode ended by termination (the robot fell)."""
    seed: int
    """The episode's reset seed."""
    fps: int
    frame_every: int

    @property
    def seconds(self) -> float:
        """How long the GIF plays."""
        return len(self.frames) / self.fps


def preference_schedule(preferences: Any, n_objectives: int,
                        max_steps: int | None = None) -> np.ndarray:
    """``[steps, d]``: one preference ``(d,)`` held for ``max_steps`` (default
    :data:`DEFAULT_STEPS`), a per-step array ``[T, d]`` cut to ``max_steps`` rows when given,
    or a :class:`e2m2.preferences.PreferenceSchedule` (anything with ``at(steps) -> [T, d]``)
    read at steps ``0 .. max_steps - 1``; every row must be a valid preference.

    Raises:
        PreferenceError: a bad preference or row (named), or ``max_steps`` beyond the schedule.
    """
    if max_steps is not None and not (isinstance(max_steps, int | np.integer)
                                      and not isinstance(max_steps, bool) and max_steps >= 1):
        raise PreferenceError(f"max_steps={max_steps!r} is not allowed: an integer >= 1")
    if callable(getattr(preferences, "at", None)):  # a preference-shift schedule
        preferences = preferences.at(np.arange(DEFAULT_STEPS if max_steps is None
                                               else int(max_steps)))
    arr = preferences if isinstance(preferences, np.ndarray) else np.asarray(preferences,
                                                                             dtype=object)
    if arr.ndim == 2:
        schedule = validate_preferences(preferences, n_objectives)
        if max_steps is not None and max_steps > len(schedule):
            raise PreferenceError(f"max_steps={max_steps} is not allowed: the preference "
                                  f"schedule has only {len(schedule)} steps")
        return schedule[:max_steps] if max_steps is not None else schedule
    w = validate_preference(preferences, n_objectives)
    return np.tile(w, (max_steps if max_steps is not None else DEFAULT_STEPS, 1))


class _Stage:
    """One batched env copy and a frame source, reused across the episodes of a front."""

    def __init__(self, env_name: str, observations: str, width: int, height: int,
                 camera: Any, renderer: Callable[[Any], np.ndarray] | None) -> None:
        scenario = get_scenario(env_name)
        if scenario.kind != "mamujoco":
            raise ValueError(f"{env_name} is not a MuJoCo robot: nothing to render")
        if renderer is None:
            gl_backend()  # before mujoco may be imported by the env, so MUJOCO_GL holds
        from e2m2.envs import make_batched

        self.env = make_batched(env_name, 1, autoreset=False, observations=observations)
        self.scenario = scenario
        self.own_renderer = renderer is None
        try:
            self.renderer = (renderer if renderer is not None
                             else FrameRenderer(self.env.model, width, height, camera))
        except BaseException:
            self.env.close()
            raise

    def episode(self, policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
                schedule: np.ndarray, seed: int, fps: int, frame_every: int,
                bar: Any) -> RenderedEpisode:
        env, data = self.env, self.env.datas[0]
        frames: list[np.ndarray] = []

        def first_frame() -> None:
            frames.append(self.renderer(data))
            if self.own_renderer and is_blank(frames[0]):
                stats = frame_statistics(frames[0])
                raise RenderBackendError(
                    f"MUJOCO_GL={self.renderer.backend} drew a blank frame (std "
                    f"{stats['std']:.1f}, {stats['distinct_colors']} colours): the GL driver is "
                    f"broken; {INSTALL_HINT}")
            bar.update(1)

        def frame_after(t: int, ended: int) -> None:
            if t % frame_every == 0 or ended or t == len(schedule):
                frames.append(self.renderer(data))
                bar.update(1)

        # the sweep's and the shift's rollout, one copy, the preference of the step in force
        done = lockstep_rollout(env, policy, [int(seed)], lambda t: schedule[t][None, :],
                                on_step=frame_after, on_reset=first_frame,
                                max_steps=len(schedule))
        returns, steps, terminated = done.returns[0], int(done.lengths[0]), bool(
            done.terminated[0])
        return RenderedEpisode(frames=np.stack(frames), returns=returns,
                               preferences=np.array(schedule[:steps]),
                               objective_names=tuple(env.objective_names), steps=steps,
                               terminated=terminated, seed=int(seed), fps=int(fps),
                               frame_every=int(frame_every))

    def close(self) -> None:
        if self.own_renderer:
            self.renderer.close()
        self.env.close()


def _check_video(fps: Any, frame_every: Any) -> None:
    for name, value, low, high in (("fps", fps, 1, 50), ("frame_every", frame_every, 1, None)):
        if not (isinstance(value, int | np.integer) and not isinstance(value, bool)
                and value >= low and (high is None or value <= high)):
            allowed = f"in [{low}, {high}]" if high else f">= {low}"
            raise ValueError(f"{name}={value!r} is not allowed: an integer {allowed}")


def _frames_of(schedule: np.ndarray, frame_every: int) -> int:
    return 1 + -(-len(schedule) // frame_every)


def render_policy(env_name: str, policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
                  preferences: Any, *, seed: int = 0, observations: str = "paper",
                  width: int = WIDTH, height: int = HEIGHT, fps: int = FPS,
                  max_steps: int | None = None, camera: Any = None,
                  frame_every: int = FRAME_EVERY,
                  renderer: Callable[[Any], np.ndarray] | None = None,
                  progress: bool = False) -> RenderedEpisode:
    """Frames and returns of one deterministic episode of any ``policy(obs [1, A, O], w [1, d])
    -> [1, A, act]`` on ``env_name``.

    ``preferences`` is one preference ``(d,)`` held for ``max_steps`` steps (default
    :data:`DEFAULT_STEPS`) or a per-step schedule ``[T, d]`` (run for its ``T`` steps, or the
    first ``max_steps``). The episode starts from ``seed`` and stops early if the robot falls
    or reaches the time limit. ``camera``: None follows the robot (the model's ``track``
    camera, else :func:`tracking_camera`), a camera name/id, or an ``MjvCamera``.
    ``renderer(data) -> frame`` replaces the offscreen :class:`FrameRenderer` (tests draw
    without OpenGL). A trained run's folder: :func:`e2m2.learn.policy.render_trained_episode`.

    Raises:
        RenderBackendError: no OpenGL backend (:data:`INSTALL_HINT`).
        PreferenceError: a bad preference or schedule row.
    """
    _check_video(fps, frame_every)
    schedule = preference_schedule(preferences, get_scenario(env_name).n_objectives, max_steps)
    stage = _Stage(env_name, observations, width, height, camera, renderer)
    try:
        with tqdm(total=_frames_of(schedule, frame_every), desc="render", unit="frame",
                  leave=False, disable=not progress) as bar:
            return stage.episode(policy, schedule, seed, fps, frame_every, bar)
    finally:
        stage.close()


def parse_preferences(text: Any, n_objectives: int,
                      what: str = "--preferences") -> np.ndarray:
    """``"0.99,0.01;0.5,0.5"`` (preferences separated by ``;``, weights by ``,``) ->
    ``[n, d]``, each row a valid preference.

    Raises:
        PreferenceError: naming ``what``, the text and what is allowed.
    """
    example = ";".join(",".join(f"{x:g}" for x in w) for w in FRONT_PREFERENCES)
    rows = [] if not isinstance(text, str) else [r for r in text.split(";") if r.strip()]
    try:
        values = [[float(x) for x in row.split(",")] for row in rows]
    except ValueError:
        values = None
    if not rows or values is None:
        raise PreferenceError(f"{what}={text!r} is not allowed: preferences separated by ';', "
                              f"weights by ',', e.g. {example!r}")
    try:
        return validate_preferences(values, n_objectives)
    except PreferenceError as err:
        raise PreferenceError(f"{what}={text!r} is not allowed: {err}") from None


def gif_stem(w: Sequence[float]) -> str:
    """``front_w0.99`` for [0.99, 0.01] (two objectives: the first weight names it), else
    ``front_w0.2_0.3_0.5``."""
    shown = [w[0]] if len(w) == 2 else list(w)
    return "front_w" + "_".join(f"{float(x):g}" for x in shown)


def front_preferences(env_name: str, preferences: Any = FRONT_PREFERENCES, *, fps: int = FPS,
                      frame_every: int = FRAME_EVERY) -> np.ndarray:
    """The checked ``[n, d]`` preferences of :func:`render_front` on ``env_name`` (its video
    settings checked too): what a caller validates before it loads a policy.

    Raises:
        PreferenceError: a preference that does not fit the scenario.
        ValueError: ``fps`` or ``frame_every`` out of range.
    """
    _check_video(fps, frame_every)
    return validate_preferences(preferences, get_scenario(env_name).n_objectives)


def render_front(env_name: str, policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 out_dir: str | os.PathLike, preferences: Any = FRONT_PREFERENCES, *,
                 steps: int = DEFAULT_STEPS, seed: int = 0, observations: str = "paper",
                 label: dict[str, Any] | None = None, width: int = WIDTH,
                 height: int = HEIGHT, fps: int = FPS, frame_every: int = FRAME_EVERY,
                 camera: Any = None, progress: bool = False) -> list[dict[str, Any]]:
    """GIFs of ``policy`` on ``env_name`` at each preference (default: both ends of the front
    and its middle), ``steps`` steps each from the same start ``seed``, into ``out_dir``:
    ``front_w0.99.gif`` plus ``front_w0.99.json`` (``env``, then ``label``'s entries (a
    trained run's method and seed), preference, returns over the steps shown, steps,
    terminated, episode seed, frames, size).

    Returns the sidecars, each with ``path`` (the GIF) added. One env and one GL context serve
    every preference; ``progress`` shows one bar over all frames. A trained run's folder:
    :func:`e2m2.learn.policy.render_trained_front`.
    """
    out = Path(out_dir)
    prefs = front_preferences(env_name, preferences, fps=fps, frame_every=frame_every)
    d = prefs.shape[1]
    schedules = [preference_schedule(w, d, steps) for w in prefs]
    stage = _Stage(env_name, observations, width, height, camera, None)
    written = []
    bar = tqdm(total=sum(_frames_of(s, frame_every) for s in schedules), desc="render",
               unit="frame", leave=False, disable=not progress)
    try:
        for w, schedule in zip(prefs, schedules, strict=True):
            start = time.perf_counter()
            episode = stage.episode(policy, schedule, int(seed), fps, frame_every, bar)
            stem = gif_stem(w)
            gif = write_gif(episode.frames, out / f"{stem}.gif", fps)
            sidecar = {
                "env": env_name, **(label or {}),
                "preference": w.tolist(), "objectives": list(episode.objective_names),
                "returns": dict(zip(episode.objective_names, episode.returns.tolist(),
                                    strict=True)),
                "steps": episode.steps, "terminated": episode.terminated,
                "episode_seed": episode.seed, "frames": len(episode.frames), "fps": fps,
                "frame_every": frame_every, "width": width, "height": height,
                "seconds": round(episode.seconds, 2), "gif": gif.name,
                "bytes": gif.stat().st_size,
                "render_s": round(time.perf_counter() - start, 2)}
            atomic_write_json(out / f"{stem}.json", sidecar)
            written.append({**sidecar, "path": str(gif)})
    finally:
        bar.close()
        stage.close()
    return written


SHIFT_GIF = "shift"
"""File stem of a rendered preference-shift episode (``shift.gif`` and ``shift.json``)."""


def shift_schedule(env_name: str, schedule: Any, steps: int = DEFAULT_STEPS, *,
                   fps: int = FPS, frame_every: int = FRAME_EVERY, what: str = "shift",
                   steps_name: str = "steps") -> PreferenceSchedule:
    """The checked schedule of :func:`render_shift` (a :class:`e2m2.preferences.
    PreferenceSchedule` or its text) on ``env_name``: what a caller validates before it
    loads a policy. ``what`` and ``steps_name`` are the names an error gives the schedule
    and the step count (a CLI's ``--shift`` and ``--steps``).

    Raises:
        PreferenceError: a schedule that does not fit the scenario, or a switch at or after
            ``steps`` (it would not be seen).
        ValueError: ``fps`` or ``frame_every`` out of range.
    """
    from e2m2.eval.shift import parse_shift

    _check_video(fps, frame_every)
    text = schedule if isinstance(schedule, str) else str(schedule)
    if isinstance(schedule, str):
        schedule = parse_shift(schedule, env_name, what=what)
    late = [s for s in schedule.switch_steps if s >= steps]
    if late:
        raise PreferenceError(f"{what}={text!r} is not allowed with {steps_name}={steps}: the "
                              f"switch at step {late[0]} would not be rendered; switches below "
                              f"{steps_name}, or more {steps_name}")
    return schedule


def render_shift(env_name: str, policy: Callable[[np.ndarray, np.ndarray], np.ndarray],
                 schedule: Any, out_dir: str | os.PathLike, *, steps: int = DEFAULT_STEPS,
                 seed: int = 0, observations: str = "paper", width: int = WIDTH,
                 height: int = HEIGHT, fps: int = FPS, frame_every: int = FRAME_EVERY,
                 camera: Any = None, progress: bool = False) -> dict[str, Any]:
    """A GIF of one episode of ``policy`` on ``env_name`` whose preference follows
    ``schedule`` (:func:`shift_schedule`, e.g. ``"0.9,0.1@0;0.1,0.9@150"``) for ``steps``
    steps from ``seed``, into ``out_dir``: ``shift.gif`` and ``shift.json`` (the schedule, its
    switch steps and segments, the objectives and the whole episode's returns (not per
    switch: those are :func:`e2m2.eval.shift.evaluate_shift`'s), steps, terminated, episode
    seed, frames, fps, size, seconds, the GIF's name and bytes, render time). Returns that
    document with the GIF's ``path``. A trained run's folder:
    :func:`e2m2.learn.policy.render_trained_shift`.

    Raises:
        PreferenceError: see :func:`shift_schedule`.
    """
    out = Path(out_dir)
    schedule = shift_schedule(env_name, schedule, steps, fps=fps, frame_every=frame_every)
    start = time.perf_counter()
    episode = render_policy(env_name, policy, schedule, seed=seed, observations=observations,
                            width=width, height=height, fps=fps, max_steps=steps,
                            camera=camera, frame_every=frame_every, progress=progress)
    gif = write_gif(episode.frames, out / f"{SHIFT_GIF}.gif", fps)
    sidecar = {
        "env": env_name, "schedule": str(schedule),
        "switch_steps": list(schedule.switch_steps),
        "segments": [{"preference": list(w), "from_step": a, "in_force_from_step": b}
                     for w, a, b in zip(schedule.preferences, schedule.starts, schedule.ends,
                                        strict=True)],
        "objectives": list(episode.objective_names),
        "returns": dict(zip(episode.objective_names, episode.returns.tolist(), strict=True)),
        "steps": episode.steps, "terminated": episode.terminated, "episode_seed": episode.seed,
        "frames": len(episode.frames), "fps": fps, "frame_every": frame_every, "width": width,
        "height": height, "seconds": round(episode.seconds, 2), "gif": gif.name,
        "bytes": gif.stat().st_size, "render_s": round(time.perf_counter() - start, 2)}
    atomic_write_json(out / f"{SHIFT_GIF}.json", sidecar)
    return {**sidecar, "path": str(gif)}
