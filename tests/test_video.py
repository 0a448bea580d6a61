"""Videos: a saved policy's test episodes and the scripted demonstrator, rendered offscreen."""
import os
import subprocess
import sys

import imageio
import numpy as np

import video

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def run(script, *args, cwd):
    # MUJOCO_GL unset, as on a new headless machine: the scripts must choose offscreen rendering themselves
    env = {k: v for k, v in os.environ.items() if k != "MUJOCO_GL"}
    return subprocess.run([sys.executable, os.path.join(ROOT, script), *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600)


def test_a_video_of_a_short_fetch_reach_policy_has_one_frame_per_step_and_reset(tmp_path):
    trained = run("oe.py", "--env", "FetchReach", "--epochs", "1", "--cycles", "1", "--test-episodes", "1",
                  "--hidden", "16", "--layers", "1", "--no-progress", "--run-dir", str(tmp_path / "reach"), cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr
    out = run("oe.py", "--play", str(tmp_path / "reach"), "--video", str(tmp_path / "reach.mp4"),
              "--video-episodes", "2", "--no-progress", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "video: 2 episodes" in out.stdout
    reader = imageio.get_reader(str(tmp_path / "reach.mp4"))
    assert reader.count_frames() == 2 * (50 + 1)              # FetchReach's horizon is 50
    again = run("oe.py", "--play", str(tmp_path / "reach"), "--video", str(tmp_path / "reach.mp4"), cwd=tmp_path)
    assert again.returncode == 2 and "exists" in again.stderr    # never overwritten


def test_a_demonstrator_gif_of_two_episodes_unless_told_shows_success_as_a_green_border(tmp_path):
    out = run("demos.py", "--env", "FetchPickAndPlace", "--video", str(tmp_path / "d.gif"), cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "demonstrator video, 2 episodes" in out.stdout
    frames = imageio.v3.imread(str(tmp_path / "d.gif"))
    assert frames.shape[0] == 2 * 51
    corner = frames[-1, 1, 1].astype(int)
    assert np.abs(corner - video.SUCCESS_RGB).max() < 40          # the demonstrator succeeds: green


def oe_horizon(name: str) -> int:
    import envs
    import oe
    return envs.env_dims(envs.make_env(oe.Config(env=name, demos="none")))["T"]


def test_a_video_of_a_stacking_policy_renders_offscreen_with_mujoco_gl_unset(tmp_path):
    """FetchStack renders with mujoco.Renderer, whose GL backend mujoco picks at import, before --video is read."""
    trained = run("oe.py", "--env", "FetchStack1", "--demos", "none", "--epochs", "1", "--cycles", "1",
                  "--test-episodes", "1", "--hidden", "16", "--layers", "1", "--no-progress",
                  "--run-dir", str(tmp_path / "stack"), cwd=tmp_path)
    assert trained.returncode == 0, trained.stderr
    out = run("oe.py", "--play", str(tmp_path / "stack"), "--video", str(tmp_path / "stack.gif"),
              "--video-episodes", "1", "--no-progress", cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    frames = imageio.v3.imread(str(tmp_path / "stack.gif"))
    assert frames.shape[0] == oe_horizon("FetchStack1") + 1 and frames[0].std() > 0    # a picture, not a blank


def test_a_stacking_demonstrator_video_exits_without_a_teardown_traceback(tmp_path):
    """FetchStack's mujoco.Renderer must be closed before exit: freed by the garbage collector after mujoco's
    EGL module is gone, it printed two 'Exception ignored' tracebacks under a successful run."""
    out = run("demos.py", "--env", "FetchStack1", "--episodes", "1", "--video", str(tmp_path / "d.gif"),
              cwd=tmp_path)
    assert out.returncode == 0, out.stderr
    assert "Traceback" not in out.stderr, out.stderr


def test_the_border_is_green_for_success_and_red_for_failure():
    frame = np.zeros((20, 20, 3), np.uint8)
    ok, = video.bordered([frame], success=True)
    bad, = video.bordered([frame], success=False)
    assert tuple(ok[0, 0]) == video.SUCCESS_RGB and tuple(bad[-1, -1]) == video.FAILURE_RGB
    assert (ok[10, 10] == 0).all()                                 # the picture itself is untouched
