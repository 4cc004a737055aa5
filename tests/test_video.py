"""Episode videos (issue 13, ask 2): real time under ActionRepeat, the safety panel, GIFs."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from render_utils import requires_gl

from agents import ActionRepeat

pytest.importorskip("moviepy")

from agents.video import (  # noqa: E402
    RealTimeRecordVideo,
    SafetyPanel,
    _read_video,
    record_video,
    video_gif,
)


class _Frames(gym.Env):
    """A 500 Hz environment without GL: its frame shows the step count as a grey level."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 500}
    observation_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)

    def __init__(self, render_mode="rgb_array", length=100):
        self.render_mode = render_mode
        self.length = length
        self.k = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.k += 1
        info = {"cost": float(self.k % 3 == 0), "obstacle_distance": 0.2 + 0.001 * self.k}
        return np.zeros(1, np.float32), 0.0, False, self.k >= self.length, info

    def render(self):
        return np.full((48, 64, 3), self.k % 256, dtype=np.uint8)


def _run(env, episodes=1, action=None):
    for e in range(episodes):
        env.reset(seed=e)
        done = False
        while not done:
            *_, term, trunc, _ = env.step(np.zeros(env.action_space.shape, np.float32))
            done = term or trunc
    env.close()


def test_action_repeat_sets_render_fps():
    assert ActionRepeat(_Frames(), repeat=10).metadata["render_fps"] == 50.0
    assert ActionRepeat(_Frames(), repeat=4).metadata["render_fps"] == 125.0
    assert _Frames().metadata["render_fps"] == 500  # the inner env's is unchanged


@pytest.mark.parametrize(
    ("repeat", "frame_every", "fps"), [(1, 10, 50), (10, 1, 50), (4, 3, 125 / 3)]
)
def test_videos_play_at_real_time(tmp_path, repeat, frame_every, fps):
    """One episode of 100 inner steps (0.2 s) gives a video of 0.2 s."""
    env = _Frames(length=100)
    if repeat > 1:
        env = ActionRepeat(env, repeat=repeat)
    rec = RealTimeRecordVideo(
        env, str(tmp_path / "v"), name_prefix="x", episode_trigger=lambda e: True
    )
    assert rec.frame_every == frame_every
    _run(rec)
    got_fps, frames = _read_video(tmp_path / "v" / "x-episode-0.mp4")
    assert got_fps == pytest.approx(fps, rel=1e-2)
    steps = 100 // repeat
    # the reset frame and every k-th step (moviepy's writer may drop the last one)
    assert len(frames) in (1 + steps // frame_every, steps // frame_every)
    assert len(frames) / got_fps == pytest.approx(0.2, abs=1.5 / got_fps)


def test_record_video_first_n_episodes_with_the_panel(tmp_path):
    v = tmp_path / "v"
    env = record_video(ActionRepeat(_Frames(length=40), repeat=10), v, "run", episodes=2)
    _run(env, episodes=3)
    assert sorted(p.name for p in v.iterdir()) == ["run-episode-0.mp4", "run-episode-1.mp4"]
    _, frames = _read_video(v / "run-episode-0.mp4")
    assert frames[0].shape[0] > 48 and frames[0].shape[1] == 64  # the panel under the scene
    with pytest.raises(ValueError, match="episodes must be >= 1"):
        record_video(_Frames(), tmp_path, episodes=0)


def test_safety_panel_shows_the_figures():
    env = SafetyPanel(ActionRepeat(_Frames(), repeat=10), title="x", safety_distance=0.25)
    env.reset(seed=0)
    env.step(np.zeros(1, np.float32))
    text = " ".join(t for line in env.panel_lines() for t, _ in line)
    assert "obstacle 0.201 m < D_min" in text and "no filter" in text  # min over the inner steps
    env._info = {
        "obstacle_distance": 0.4,
        "tank_energy": 0.5,
        "n_interventions": 3,
        "n_inner_steps": 10,
    }
    text = " ".join(t for line in env.panel_lines() for t, _ in line)
    assert "tank 0.500 J" in text and "filter ON  (3/10)" in text and "D_min" not in text
    assert "person" not in text
    env._info = {
        "obstacle_distance": 0.4,
        "human_distance": 0.12,
        "human_closest_region": "upper_arm",
    }
    text = " ".join(t for line in env.panel_lines() for t, _ in line)
    assert "person 0.120 m (upper arm) < D_min" in text
    frame = env.render()
    assert frame.shape[1] == 64 and frame.shape[0] > 48
    assert (frame[:48] == env.env.render()).all()  # the scene itself untouched


def test_video_gif_side_by_side(tmp_path):
    for name in ("a", "b"):
        rec = RealTimeRecordVideo(
            _Frames(length=200 if name == "a" else 100),
            str(tmp_path / name),
            name_prefix=name,
            episode_trigger=lambda e: True,
        )
        _run(rec)
    gif = video_gif(
        [tmp_path / "a" / "a-episode-0.mp4", tmp_path / "b" / "b-episode-0.mp4"],
        tmp_path / "ab.gif",
        width=32,
    )
    from PIL import Image

    im = Image.open(gif)
    n_a = len(_read_video(tmp_path / "a" / "a-episode-0.mp4")[1])  # 0.4 s at 50 fps
    assert im.size == (64, 24) and im.n_frames == -(-n_a // 5)  # at 10 fps; b holds its last


@requires_gl
def test_demo_records_both_runs_and_a_gif(tmp_path, capsys):
    from scripts import demo

    rows = demo.main(
        [
            "--scenario",
            "paper_obstacle",
            "--seconds",
            "0.1",
            "--video",
            str(tmp_path / "v"),
            "--gif",
            str(tmp_path / "demo.gif"),
        ]
    )
    assert [r["filter"] for r in rows] == [True, False]
    for name in ("with_filter", "without_filter"):
        fps, frames = _read_video(tmp_path / "v" / f"{name}-episode-0.mp4")
        assert fps == 50 and len(frames) in (5, 6)  # 50 steps: every 10th, and the reset
        assert frames[0].std() > 5.0  # a rendered scene, not a blank frame
    assert (tmp_path / "demo.gif").stat().st_size > 0
    assert "GIF:" in capsys.readouterr().out


@requires_gl
def test_evaluate_records_the_first_episodes(tmp_path):
    from scripts import evaluate

    evaluate.main(
        [
            "--policy",
            "goal_p",
            "--episodes",
            "2",
            "--max-steps",
            "5",
            "--no-plot",
            "--out",
            str(tmp_path / "eval"),
            "--video",
            str(tmp_path / "v"),
            "--video-episodes",
            "1",
        ]
    )
    assert [p.name for p in (tmp_path / "v").iterdir()] == ["filter_on-episode-0.mp4"]
    fps, frames = _read_video(tmp_path / "v" / "filter_on-episode-0.mp4")
    assert fps == 50 and len(frames) >= 5  # ActionRepeat(10): one frame per policy step


@requires_gl
def test_paper_experiments_record_each_run(tmp_path):
    from agents import paper

    paper.run_experiments(["guided"], None, time_scale=0.05, video_dir=tmp_path / "v")
    assert [p.name for p in (tmp_path / "v").iterdir()] == ["guided-episode-0.mp4"]
    fps, frames = _read_video(tmp_path / "v" / "guided-episode-0.mp4")
    # 10 s x 0.05 = 0.5 s at 500 Hz, recorded at real time: 50 frames a second
    assert fps == 50 and 20 <= len(frames) <= 30
