"""Record one episode of any two policies as an animated GIF."""

from __future__ import annotations

from . import dogsheep_v0
from .atomic import atomic_path
from .params import GameParams


def play_frames(sheep, dog, params: GameParams, seed: int = 0, options=None):
    """Play one episode with ``render_mode="rgb_array"``; returns the frames
    (H×W×3 uint8 arrays, the start included) and the final info."""
    env = dogsheep_v0.parallel_env(render_mode="rgb_array", **params.as_dict())
    obs, info = env.reset(seed=seed, options=options)
    frames = [env.render()]
    while env.agents:
        actions = {"dog_0": dog(obs["dog_0"][None])[0], "sheep_0": sheep(obs["sheep_0"][None])[0]}
        obs, _, _, _, info = env.step(actions)
        frames.append(env.render())
    env.close()
    return frames, info["sheep_0"]


def save_gif(frames, path: str, fps: int = 20):
    """Write frames as a looping GIF, atomically (a temporary file renamed)."""
    if not str(path).lower().endswith(".gif"):
        raise ValueError(f"invalid output path {path!r}: must end in .gif")
    from PIL import Image

    images = [Image.fromarray(f) for f in frames]
    with atomic_path(path) as tmp:
        images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:],
                       duration=max(1, round(1000 / fps)), loop=0)
