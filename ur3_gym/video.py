"""Write rendered episodes to animated GIF files (Pillow only: no ffmpeg or moviepy needed)."""

from __future__ import annotations

import pathlib

import numpy as np

__all__ = ["save_gif", "record_episode"]


def save_gif(frames: list[np.ndarray], path: str | pathlib.Path, fps: float = 25.0) -> pathlib.Path:
    """Save RGB frames as an animated GIF.

    Args:
        frames: (H, W, 3) uint8 images, at least one.
        path: Output file; parent folders are created.
        fps: Frames per second.

    Returns:
        The path written.
    """
    from PIL import Image

    if not frames:
        raise ValueError("save_gif: expected at least one frame, got none")
    shapes = {np.shape(f) for f in frames}
    if len(shapes) != 1 or len(next(iter(shapes))) != 3 or next(iter(shapes))[2] != 3:
        raise ValueError(f"save_gif: expected frames of one (H, W, 3) shape, got shapes {sorted(shapes)}")
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    images = [Image.fromarray(np.asarray(f, dtype=np.uint8)) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0)
    return path


def record_episode(env, policy, path: str | pathlib.Path, seed: int | None = None, every: int = 1) -> pathlib.Path:
    """Run one episode of an ``rgb_array`` env with ``policy`` and save every ``every``-th frame as a GIF.

    Args:
        env: An environment created with ``render_mode="rgb_array"``.
        policy: Object with SB3's ``predict(obs, state, episode_start, deterministic) -> (action, state)``.
        path: Output GIF.
        seed: Reset seed.
        every: Keep one frame in ``every``.

    Returns:
        The path written.
    """
    if env.render_mode != "rgb_array":
        raise ValueError(f"record_episode: expected an env with render_mode='rgb_array', got {env.render_mode!r}")
    obs, _ = env.reset(seed=seed)
    frames, state, start, k, done = [env.render()], None, True, 0, False
    while not done:
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=True)
        obs, _, terminated, truncated, _ = env.step(action)
        start, k, done = False, k + 1, terminated or truncated
        if k % every == 0 or done:
            frames.append(env.render())
    fps = env.metadata.get("render_fps", 25) / every
    return save_gif(frames, path, fps=fps)
