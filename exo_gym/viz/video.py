"""Rollouts to an mp4 (``exo-gym view --video OUT.mp4``): MuJoCo's offscreen renderer, several rollouts side by
side, each tile labelled, written with imageio's ffmpeg (``imageio-ffmpeg``, the ``video`` extra).

Headless rendering needs an OpenGL backend chosen before MuJoCo is imported: ``MUJOCO_GL=egl`` (the CLI sets it
when it is unset). Frames are taken every ``stride`` control steps (``fps`` = 1 / (stride x control_dt): 50 fps
at the 100 Hz control rate); a shorter rollout holds its last frame until the longest ends.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from exo_gym.errors import ParameterError

#: tile size [px]: multiples of 16, so the H.264 encoder takes the frames as they are (no resize)
TILE_W, TILE_H = 480, 352
MAX_COLS = 3


class FrameGrabber:
    """An ``on_step(sim)`` callback for :func:`exo_gym.rollout.rollout` that renders every ``stride``-th step
    (and the first) with the model's ``side`` camera."""

    def __init__(self, sim, stride: int = 2, width: int = TILE_W, height: int = TILE_H):
        import mujoco

        self.sim, self.stride, self.frames, self._k = sim, stride, [], 0
        self._r = mujoco.Renderer(sim.model, height=height, width=width)
        cams = [sim.model.camera(i).name for i in range(sim.model.ncam)]
        self._cam = "side" if "side" in cams else -1

    def __call__(self, sim) -> None:
        if self._k % self.stride == 0:
            self._r.update_scene(sim.data, camera=self._cam)
            self.frames.append(self._r.render().copy())
        self._k += 1

    def close(self) -> None:
        self._r.close()


def _label(frame: np.ndarray, text: str) -> np.ndarray:
    from PIL import Image, ImageDraw

    img = Image.fromarray(frame)
    d = ImageDraw.Draw(img)
    d.rectangle([0, 0, 8 + 7 * len(text), 20], fill=(0, 0, 0))
    d.text((4, 4), text, fill=(255, 255, 255))
    return np.asarray(img)


def tile(frames: list[np.ndarray], labels: list[str]) -> np.ndarray:
    """One video frame: the rollouts' frames in a grid of up to ``MAX_COLS`` columns, each labelled."""
    n = len(frames)
    cols = min(n, MAX_COLS)
    rows = -(-n // cols)
    h, w = frames[0].shape[:2]
    out = np.zeros((rows * h, cols * w, 3), dtype=np.uint8)
    for i, (f, lab) in enumerate(zip(frames, labels)):
        r, c = divmod(i, cols)
        out[r * h : (r + 1) * h, c * w : (c + 1) * w] = _label(f, lab)
    return out


def write_video(path, runs: list[tuple[str, list[np.ndarray]]], fps: float) -> tuple[int, float]:
    """Write the labelled rollouts' frames side by side to ``path`` (mp4); returns (frames, duration [s])."""
    try:
        import imageio.v2 as imageio
    except ImportError:  # pragma: no cover
        raise ParameterError("--video needs imageio and imageio-ffmpeg: pip install -e .[video]") from None
    if not runs or not all(fr for _, fr in runs):
        raise ParameterError("--video: no frames were rendered")
    n = max(len(fr) for _, fr in runs)
    p = Path(path)
    tmp = p.with_name(p.stem + ".tmp" + p.suffix)
    with imageio.get_writer(str(tmp), fps=fps, codec="libx264", quality=7, macro_block_size=16, ffmpeg_log_level="error") as w:
        for k in range(n):
            w.append_data(tile([fr[min(k, len(fr) - 1)] for _, fr in runs], [lab for lab, _ in runs]))
    tmp.replace(p)
    return n, n / fps
