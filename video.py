"""Videos of test episodes: `python oe.py --play RUN --video out.mp4` (or `.gif`) and
`python demos.py --env ... --video out.gif` for the scripted demonstrator.

Each episode is rendered offscreen (MUJOCO_GL=egl on Linux where it is unset; `oe.py` and
`demos.py` set it when --video is given and it is unset) and written by imageio: mp4 through
imageio-ffmpeg (which ships its own ffmpeg), GIF through Pillow. Every frame of an episode gets a
coloured border saying how it ended, green for success and red for failure, so that the outcome is
visible at a glance and in a GIF without captions. An episode of horizon T gives T + 1 frames
(its reset and every step).
"""
from __future__ import annotations

import os
import sys

import numpy as np

BORDER = 6                                     # pixels of the success/failure border
SUCCESS_RGB, FAILURE_RGB = (40, 180, 60), (210, 40, 40)
FPS = 25                                       # the Fetch envs' control rate: 25 steps per simulated second
SIZE = 240                                     # frame width and height, small enough for a README GIF


def use_offscreen_gl():
    """Render without a screen: MUJOCO_GL=egl where it is unset, on Linux (unset, the renderers would try
    GLFW, which needs a display). Gymnasium's renderer reads the variable when it makes its first GL
    context; mujoco.Renderer (FetchStack's) uses the backend mujoco chose from it at `import mujoco`,
    which has happened by now, so that choice is made again here as mujoco would have made it."""
    if "MUJOCO_GL" in os.environ or not sys.platform.startswith("linux"):
        return
    os.environ["MUJOCO_GL"] = "egl"
    chosen = sys.modules.get("mujoco.rendering.classic.gl_context")
    if chosen is not None:
        from mujoco.egl import GLContext
        chosen.GLContext = GLContext


def bordered(frames: list, success: bool) -> list:
    colour = np.array(SUCCESS_RGB if success else FAILURE_RGB, np.uint8)
    out = []
    for f in frames:
        f = np.array(f[..., :3], np.uint8)
        f[:BORDER], f[-BORDER:], f[:, :BORDER], f[:, -BORDER:] = colour, colour, colour, colour
        out.append(f)
    return out


def record_episodes(env, new_policy, episodes: int, seed: int, progress: bool = True) -> tuple[list, list]:
    """Frames (with borders) and success of `episodes` episodes in env (render_mode rgb_array), each
    acted by a fresh policy = new_policy(), policy(obs) -> action; resets seeded seed, seed + 1, ...
    Closes env at the end: a GL context left to the garbage collector is freed at interpreter exit,
    after mujoco's EGL module is torn down, which prints a traceback."""
    from tqdm import tqdm
    frames, successes = [], []
    try:
        for e in tqdm(range(episodes), desc="rendering episodes", disable=not progress, leave=False):
            obs, _ = env.reset(seed=seed + e)
            policy = new_policy()
            episode, info = [env.render()], {"is_success": 0.0}
            for _ in range(env.spec.max_episode_steps):
                obs, _, _, _, info = env.step(policy(obs))
                episode.append(env.render())
            successes.append(bool(info["is_success"]))
            frames += bordered(episode, successes[-1])
    finally:
        env.close()
    return frames, successes


def write(path: str, frames: list, fps: int = FPS):
    """mp4 (imageio-ffmpeg) or GIF (Pillow), by the file name; the callers write to a temporary name
    and rename it (runlog.write_atomically), so that a failure leaves no half video."""
    import imageio.v3 as iio
    ext = os.path.splitext(path)[1].lower()
    if ext not in (".mp4", ".gif"):
        raise ValueError(f"--video writes .mp4 or .gif, not {ext or 'a file without extension'}")
    if ext == ".gif":
        iio.imwrite(path, np.stack(frames), duration=1000 / fps, loop=0)
    else:
        iio.imwrite(path, np.stack(frames), fps=fps, codec="libx264", macro_block_size=1)
