"""Episode videos: Gymnasium's ``RecordVideo`` at real time, with a safety panel under the scene.

```python
env = make_env(config.replace(env_kwargs={"render_mode": "rgb_array"}), monitor=False)
env = record_video(env, "videos/", name_prefix="sac", episodes=3)  # the first 3 episodes
...  # run the episodes; each file is written when the next episode starts or on env.close()
```

* :class:`SafetyPanel`: ``render()`` returns the frame with a strip under it: the simulated
  time, the obstacle distance (red inside D_min), the tank energy, and whether the filter changed
  the command (its ``intervened`` flag, or ``n_interventions`` of the inner steps under
  ``ActionRepeat``). It reads the last ``info`` the environment returned; keys the environment
  does not report (no filter: no tank) are left out.
* :class:`RealTimeRecordVideo`: ``gymnasium.wrappers.RecordVideo`` that keeps every k-th frame
  so that the video has at most ``max_fps`` frames per second and plays at real time: a 500 Hz
  environment gives every 10th step at 50 fps; under ``ActionRepeat(10)`` (``render_fps`` 50)
  every policy step.
* :func:`record_video`: both, around an environment made with ``render_mode="rgb_array"``.
* :func:`video_gif`: a short GIF from recorded videos (side by side when several), for docs.

Needs moviepy (``RecordVideo``'s writer, with imageio-ffmpeg): the ``video`` extra.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.wrappers import RecordVideo

__all__ = ["RealTimeRecordVideo", "SafetyPanel", "record_video", "video_gif"]

_GREEN, _RED, _ORANGE, _WHITE, _GREY = (
    (90, 200, 90),
    (235, 70, 60),
    (245, 165, 40),
    (235, 235, 235),
    (150, 150, 150),
)


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except TypeError:  # Pillow < 10.1: a fixed bitmap font
        return ImageFont.load_default()


class SafetyPanel(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """``render()``: the inner frame with a panel of the safety figures under it.

    Args:
        env: an environment with ``render_mode="rgb_array"`` (filtered or not; under
            ``ActionRepeat`` or not).
        title: a label on the panel's first line (e.g. ``"with the filter"``).
        safety_distance: D_min [m] (default: the environment's ``safety_distance``).
    """

    def __init__(self, env: gym.Env, title: str = "", safety_distance: float | None = None) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, title=title, safety_distance=safety_distance)
        gym.Wrapper.__init__(self, env)
        self.title = str(title)
        self._d_min = safety_distance
        self._info: dict[str, Any] = {}

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._info = dict(info)
        return obs, info

    def step(self, action):
        out = self.env.step(action)
        self._info = out[4]
        return out

    @property
    def safety_distance(self) -> float:
        if self._d_min is None:
            return float(getattr(self.env.unwrapped, "safety_distance", 0.25))
        return float(self._d_min)

    def panel_lines(self) -> list[list[tuple[str, tuple[int, int, int]]]]:
        """The panel's text: two lines of ``(text, colour)`` pieces."""
        i = self._info
        t = float(getattr(getattr(self.env.unwrapped, "data", None), "time", 0.0))
        first = [(f"t = {t:5.2f} s", _WHITE)]
        if self.title:
            first.insert(0, (self.title + "   ", _WHITE))
        second: list[tuple[str, tuple[int, int, int]]] = []
        if "obstacle_distance" in i:
            d = float(i["obstacle_distance"])
            inside = d < self.safety_distance
            second.append(
                (f"obstacle {d:.3f} m" + (" < D_min" if inside else ""), _RED if inside else _GREEN)
            )
        if "human_distance" in i:  # a person in the scene
            d = float(i["human_distance"])
            inside = d < self.safety_distance
            region = str(i.get("human_closest_region", "")).replace("_", " ")
            text = f"   person {d:.3f} m" + (f" ({region})" if region else "")
            second.append((text + (" < D_min" if inside else ""), _RED if inside else _GREEN))
        if "tank_energy" in i:
            second.append((f"   tank {float(i['tank_energy']):.3f} J", _WHITE))
        if "n_interventions" in i and "n_inner_steps" in i and "tank_energy" in i:
            n, m = int(i["n_interventions"]), int(i["n_inner_steps"])
            second.append((f"   filter {'ON ' if n else 'off'} ({n}/{m})", _ORANGE if n else _GREY))
        elif "intervened" in i:
            on = bool(i["intervened"])
            second.append((f"   filter {'ON' if on else 'off'}", _ORANGE if on else _GREY))
        elif "tank_energy" not in i:
            second.append(("   no filter", _GREY))
        return [first, second]

    def render(self):
        frame = self.env.render()
        if not isinstance(frame, np.ndarray):
            return frame
        from PIL import Image, ImageDraw

        h, w = frame.shape[:2]
        size = max(10, h // 24)
        panel_h = 3 * size
        img = Image.new("RGB", (w, h + panel_h), (20, 20, 24))
        img.paste(Image.fromarray(np.ascontiguousarray(frame[..., :3])), (0, 0))
        draw = ImageDraw.Draw(img)
        font = _font(size)
        for row, pieces in enumerate(self.panel_lines()):
            x, y = size // 2, h + size // 3 + row * int(1.3 * size)
            for text, colour in pieces:
                draw.text((x, y), text, fill=colour, font=font)
                x += int(draw.textlength(text, font=font))
        return np.asarray(img)


class RealTimeRecordVideo(RecordVideo):
    """``RecordVideo`` keeping every ``k``-th frame, ``k = ceil(render_fps / max_fps)``, written at
    ``render_fps / k`` frames per second: real time.

    Args:
        env, video_folder, episode_trigger, name_prefix, ...: as ``RecordVideo``'s.
        max_fps: the most frames per second the video gets (50).
    """

    def __init__(self, env: gym.Env, video_folder: str, max_fps: float = 50.0, **kwargs: Any):
        fps = float(env.metadata.get("render_fps") or 30)
        self.frame_every = max(1, math.ceil(fps / max_fps - 1e-9))
        video_fps = fps / self.frame_every
        kwargs.setdefault("fps", int(video_fps) if video_fps.is_integer() else video_fps)
        super().__init__(env, video_folder, **kwargs)
        self._frames_seen = 0

    def start_recording(self, video_name: str) -> None:
        super().start_recording(video_name)
        self._frames_seen = 0

    def _capture_frame(self) -> None:
        if self._frames_seen % self.frame_every == 0:
            super()._capture_frame()
        self._frames_seen += 1


def record_video(
    env: gym.Env,
    folder: str | Path,
    name_prefix: str = "episode",
    episodes: int = 1,
    panel: bool = True,
    title: str = "",
    max_fps: float = 50.0,
) -> gym.Env:
    """Record the first ``episodes`` episodes of ``env`` (made with ``render_mode="rgb_array"``)
    as ``folder/<name_prefix>-episode-<i>.mp4``, at real time, with the :class:`SafetyPanel`.

    Each file is written when the next episode starts, or on ``close()``: close the returned
    environment. ``RecordVideo`` raises ``DependencyNotInstalled`` without moviepy.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes!r}")
    if panel:
        env = SafetyPanel(env, title=title)
    n = int(episodes)
    with warnings.catch_warnings():  # several runs share a folder, each with its own prefix
        warnings.filterwarnings("ignore", message=".*Overwriting existing videos")
        return RealTimeRecordVideo(
            env,
            str(folder),
            max_fps=max_fps,
            episode_trigger=lambda e: e < n,
            name_prefix=name_prefix,
        )


def video_gif(
    videos: Sequence[str | Path],
    gif: str | Path,
    fps: float = 10.0,
    width: int = 320,
    seconds: tuple[float, float] | None = None,
    frame_filter: Callable[[np.ndarray], np.ndarray] | None = None,
) -> Path:
    """A GIF of recorded videos, side by side when several (the shorter ones hold their last
    frame), each scaled to ``width`` pixels, at ``fps``, optionally only ``seconds = (t0, t1)``."""
    from PIL import Image

    clips = []
    for v in videos:
        src_fps, frames = _read_video(v)
        idx = np.arange(0.0, len(frames), src_fps / fps).astype(int)
        if seconds is not None:
            t = idx / src_fps
            idx = idx[(t >= seconds[0]) & (t <= seconds[1])]
        clips.append([frames[k] for k in idx])
    n = max(len(c) for c in clips)
    out = []
    for k in range(n):
        tiles = []
        for c in clips:
            f = c[min(k, len(c) - 1)]
            if frame_filter is not None:
                f = frame_filter(f)
            im = Image.fromarray(f)
            im = im.resize((width, round(im.height * width / im.width)), Image.Resampling.LANCZOS)
            tiles.append(np.asarray(im))
        out.append(Image.fromarray(np.concatenate(tiles, axis=1)))
    gif = Path(gif)
    gif.parent.mkdir(parents=True, exist_ok=True)
    # one palette for every frame, from a few of them (a GIF of one palette stays small)
    sample = [
        np.asarray(out[k]) for k in np.linspace(0, len(out) - 1, min(8, len(out))).astype(int)
    ]
    palette = Image.fromarray(np.concatenate(sample, axis=0)).quantize(
        colors=128, method=Image.Quantize.MEDIANCUT
    )
    gif_frames = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in out]
    gif_frames[0].save(
        gif, save_all=True, append_images=gif_frames[1:], duration=round(1000 / fps), loop=0
    )
    return gif


def _read_video(path: str | Path) -> tuple[float, list[np.ndarray]]:
    """``(fps, frames)`` of a video file, through imageio-ffmpeg."""
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    w, h = meta["size"]
    frames = [np.frombuffer(b, dtype=np.uint8).reshape(h, w, 3) for b in reader]
    return float(meta["fps"]), frames
