"""Animated GIF (and optionally MP4) of the physics playback of a ``joints.csv``.

Rendering is MuJoCo's offscreen renderer, headless: ``MUJOCO_GL=egl`` or ``osmesa``. MuJoCo
reads ``MUJOCO_GL`` when it is first imported, so :func:`ensure_gl` must run before anything
imports ``mujoco`` (``python -m wpg_sim render`` does so). It probes the backends in a child
process and, when none works and it runs as root on Debian, installs ``libosmesa6`` itself;
otherwise it says which command to run.

The camera looks at the robot from its front left (3/4 view, slightly from above, so the soles
are visible) and follows the CoM smoothly (time constant ``FOLLOW_S``); the floor is a checker
board of 0.5 m squares. Each frame carries the generator time and, once fallen, the reason.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

__all__ = ["GLUnavailable", "ensure_gl", "render"]

BACKENDS = ("egl", "osmesa")
APT_COMMAND = ["apt-get", "install", "-y", "libosmesa6"]
AZIMUTH_DEG = 225.0  # camera direction: looking back along -x, -y (robot's front left)
ELEVATION_DEG = -18.0  # looking down [deg]
DISTANCE_M = 3.2  # from the look-at point [m]
LOOKAT_Z_M = 0.55  # height of the look-at point above the floor [m]
FOLLOW_S = 0.5  # time constant of the camera's follow of the CoM [s]

_PROBE = """
import mujoco
m = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom size='1 1 .1' type='plane'/>"
                                   "</worldbody></mujoco>")
r = mujoco.Renderer(m, 16, 16)
d = mujoco.MjData(m)
r.update_scene(d)
r.render()
r.close()
"""


class GLUnavailable(Exception):
    """No headless OpenGL backend for MuJoCo's renderer."""


def _probe(backend: str) -> bool:
    env = dict(os.environ, MUJOCO_GL=backend)
    env.pop("PYOPENGL_PLATFORM", None)  # mujoco sets it to match MUJOCO_GL
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True,
                           timeout=120)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return r.returncode == 0


def ensure_gl(verbose: bool = True) -> str:
    """Choose a working headless GL backend and export it as ``MUJOCO_GL`` (a value already
    set is kept if it works). Installs ``libosmesa6`` with apt-get when nothing works and this
    process is root; raises :class:`GLUnavailable` with the command to run otherwise."""
    if "mujoco" in sys.modules and "MUJOCO_GL" not in os.environ:
        raise GLUnavailable("mujoco was imported before ensure_gl(): set MUJOCO_GL=egl or "
                            "osmesa in the environment, or call ensure_gl() first")
    chosen = os.environ.get("MUJOCO_GL")
    candidates = (chosen,) if chosen else BACKENDS
    for backend in candidates:
        if _probe(backend):
            os.environ["MUJOCO_GL"] = backend
            return backend
    if chosen and chosen != "osmesa":
        raise GLUnavailable(f"MUJOCO_GL={chosen} does not render here; unset it to let "
                            "wpg_sim pick egl or osmesa")
    command = " ".join(APT_COMMAND)
    if hasattr(os, "geteuid") and os.geteuid() == 0 and shutil.which("apt-get"):
        if verbose:
            print(f"wpg_sim: no headless OpenGL: running `{command}`", file=sys.stderr)
        r = subprocess.run(APT_COMMAND, capture_output=True, text=True)
        if r.returncode != 0:  # stale package lists: refresh once
            subprocess.run(["apt-get", "update"], capture_output=True)
            r = subprocess.run(APT_COMMAND, capture_output=True, text=True)
        if r.returncode == 0 and _probe("osmesa"):
            os.environ["MUJOCO_GL"] = "osmesa"
            return "osmesa"
        raise GLUnavailable(f"`{command}` did not give a working renderer:\n{r.stderr.strip()}")
    raise GLUnavailable(f"no headless OpenGL for MuJoCo: install OSMesa with `sudo {command}` "
                        "(or EGL: libegl1 and Mesa), then run again")


def render(sim, joints, out: Path | str, *, width: int = 480, height: int = 360,
           fps: float = 25.0, start_s: float | None = None, end_s: float | None = None,
           after_fall_s: float = 1.0, reference=None, mp4: Path | str | None = None,
           colors: int = 255, dither: bool = True):
    """Play `joints` on `sim` and write every n-th tick's frame (n = round(1 / (fps · period)))
    to the GIF `out` (and the MP4 `mp4`). Frames from generator time `start_s` to `end_s` [s].
    The GIF has one palette of `colors` (2-256) for the whole clip; dithering hides banding
    but costs about half again in size (each frame's noise differs). Returns
    ``(verdict, frames, effective fps)``."""
    if not 2 <= colors <= 256:
        raise ValueError(f"colors = {colors}: a GIF palette has 2 to 256 colours")
    import mujoco
    from PIL import Image, ImageDraw

    from . import playback

    every = max(1, round(1.0 / (fps * joints.period)))
    fps_eff = 1.0 / (every * joints.period)
    model = sim.model
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
    model.vis.global_.offheight = max(model.vis.global_.offheight, height)
    model.vis.quality.shadowsize = 1024  # MuJoCo's 4096 costs ~50 % more per frame
    renderer = mujoco.Renderer(model, height, width)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.azimuth, cam.elevation, cam.distance = AZIMUTH_DEG, ELEVATION_DEG, DISTANCE_M
    frames: list[Image.Image] = []
    follow = {"xy": None, "t": None}
    label = width >= 200

    def frame(tick: int, s) -> None:
        xy = s.com[:2]
        if follow["xy"] is None:
            follow["xy"] = xy.copy()
        else:
            a = 1.0 - math.exp(-(s.time - follow["t"]) / FOLLOW_S)
            follow["xy"] += a * (xy - follow["xy"])
        follow["t"] = s.time
        if tick % every:
            return
        cam.lookat[:] = [follow["xy"][0], follow["xy"][1], LOOKAT_Z_M]
        renderer.update_scene(sim.data, camera=cam)
        img = Image.fromarray(renderer.render())
        if label:
            draw = ImageDraw.Draw(img)
            lines = [f"t = {joints.t[0] + s.time:5.2f} s"]
            if s.fallen:
                lines.append(f"FALLEN: {s.fall_reason}")
            for i, text in enumerate(lines):
                x0, y0, x1, y1 = draw.textbbox((6, 4 + 14 * i), text)
                draw.rectangle((x0 - 3, y0 - 2, x1 + 3, y1 + 2), fill=(255, 255, 255))
                draw.text((6, 4 + 14 * i), text, fill=(200, 0, 0) if i else (20, 20, 20))
        frames.append(img)

    try:
        verdict = playback.play(sim, joints, reference, after_fall_s=after_fall_s,
                                start_s=start_s, end_s=end_s, on_state=frame)
    finally:
        renderer.close()
    if not frames:
        raise playback.PlaybackError("no frame in the requested time range")
    ms = round(1000.0 / fps_eff)
    # One palette for the whole clip (from the first frame): no flicker between frames.
    palette = frames[0].quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    how = Image.Dither.FLOYDSTEINBERG if dither else Image.Dither.NONE
    gif = [f.quantize(palette=palette, dither=how) for f in frames]
    gif[0].save(out, save_all=True, append_images=gif[1:], duration=ms, loop=0,
                optimize=not dither, disposal=1)
    if mp4 is not None:
        _write_mp4(mp4, frames, fps_eff)
    return verdict, len(frames), fps_eff


def _write_mp4(path, frames, fps: float) -> None:
    try:
        import imageio.v2 as imageio  # type: ignore[import-not-found]
    except ImportError:
        raise GLUnavailable("MP4 needs imageio and imageio-ffmpeg: "
                            "pip install 'wpg-sim[mp4]' (the GIF was written)") from None
    with imageio.get_writer(str(path), fps=fps, codec="libx264", quality=7,
                            macro_block_size=2) as w:
        for f in frames:
            w.append_data(np.asarray(f))
