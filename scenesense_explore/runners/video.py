"""Videos of episodes: the top-down map as the robot explores it (observed free and occupied,
unknown, the true obstacles faintly, frontiers, the path and goal, the robot, the predicted
layer shaded by its vote) above a coverage-over-time strip. MP4 through ffmpeg (on the PATH
or from the ``imageio-ffmpeg`` package), a GIF when there is no ffmpeg."""

from __future__ import annotations

import json
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scenesense_explore.env.topdown import COLORS
from scenesense_explore.metrics import COVERAGE_LEVELS


@dataclass(frozen=True)
class VideoConfig:
    """Seconds, pixels: a frame every ``frame_period_s`` of simulated time, played at
    ``fps`` (default 5x real time)."""

    frame_period_s: float = 0.5
    fps: int = 10
    pixels_per_voxel: int = 4
    strip_height_px: int = 110

    def __post_init__(self) -> None:
        if self.frame_period_s <= 0 or self.fps < 1 or self.pixels_per_voxel < 1:
            raise ValueError("frame_period_s must be > 0, fps and pixels_per_voxel >= 1")


def find_ffmpeg() -> str | None:
    """The ffmpeg executable: on the PATH, else the one ``imageio-ffmpeg`` ships; None."""
    exe = shutil.which("ffmpeg")
    if exe:
        return exe
    try:
        import imageio_ffmpeg
    except ImportError:
        return None
    try:
        return imageio_ffmpeg.get_ffmpeg_exe()
    except RuntimeError:
        return None


class VideoWriter:
    """Frames (H, W, 3) uint8, all of one size, streamed to ``path`` (an MP4 through ffmpeg)
    or, without ffmpeg, collected into a GIF beside it. ``close`` returns the file."""

    def __init__(self, path: str | Path, fps: int = 10, ffmpeg: str | None = "auto") -> None:
        self.fps = fps
        self.ffmpeg = find_ffmpeg() if ffmpeg == "auto" else ffmpeg
        self.path = Path(path).with_suffix(".mp4" if self.ffmpeg else ".gif")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.frames = 0
        self.size: tuple[int, int] | None = None  # (height, width), made even
        self._proc: subprocess.Popen | None = None
        self._gif: list = []

    def write(self, frame: np.ndarray) -> None:
        frame = np.asarray(frame, np.uint8)
        if frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"a frame is (H, W, 3) uint8, got shape {frame.shape}")
        if self.size is None:
            self.size = (frame.shape[0] + frame.shape[0] % 2, frame.shape[1] + frame.shape[1] % 2)
            if self.ffmpeg:
                self._proc = self._start()
        frame = _fit(frame, self.size)
        if self._proc is not None:
            self._proc.stdin.write(frame.tobytes())
        else:
            from PIL import Image

            self._gif.append(Image.fromarray(frame).quantize(colors=128, dither=0))
        self.frames += 1

    def _start(self) -> subprocess.Popen:
        h, w = self.size
        cmd = [self.ffmpeg, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24"]
        cmd += ["-s", f"{w}x{h}", "-r", str(self.fps), "-i", "-", "-an", "-c:v", "libx264"]
        cmd += ["-pix_fmt", "yuv420p", "-crf", "26", "-preset", "veryfast", str(self.path)]
        return subprocess.Popen(cmd, stdin=subprocess.PIPE, stderr=subprocess.PIPE)

    def close(self) -> Path:
        if self.frames == 0:
            raise ValueError("no frames were written")
        if self._proc is not None:
            _, err = self._proc.communicate()
            if self._proc.returncode != 0:
                raise RuntimeError(f"ffmpeg failed writing {self.path}: {err.decode()[-400:]}")
        else:
            self._gif[0].save(
                self.path,
                save_all=True,
                append_images=self._gif[1:],
                duration=round(1000 / self.fps),
                loop=0,
            )
        h, w = self.size
        info = {"file": self.path.name, "frames": self.frames, "height": h, "width": w}
        _info_path(self.path).write_text(json.dumps({**info, "fps": self.fps}))
        return self.path


def read_video(path: str | Path) -> np.ndarray:
    """All frames of a video this module wrote, (N, H, W, 3) uint8."""
    path = Path(path)
    if path.suffix == ".gif":
        from PIL import Image, ImageSequence

        with Image.open(path) as im:
            return np.stack([np.asarray(f.convert("RGB")) for f in ImageSequence.Iterator(im)])
    info = json.loads(_info_path(path).read_text())
    ffmpeg = find_ffmpeg()
    if ffmpeg is None:
        raise RuntimeError(f"reading {path} needs ffmpeg (pip install imageio-ffmpeg)")
    cmd = [ffmpeg, "-loglevel", "error", "-i", str(path), "-f", "rawvideo", "-pix_fmt", "rgb24"]
    raw = subprocess.run([*cmd, "-"], capture_output=True, check=True).stdout
    h, w = info["height"], info["width"]
    return np.frombuffer(raw, np.uint8).reshape(-1, h, w, 3)


def _info_path(video: Path) -> Path:
    """Frame count, size and rate of a video, beside it (``video.mp4`` -> ``video.json``)."""
    return video.with_suffix(".json")


def find_video(run: str | Path) -> Path:
    """The video of a run folder (``explore --video`` wrote it)."""
    run = Path(run)
    for name in ("video.mp4", "video.gif"):
        if (run / name).exists():
            return run / name
    raise FileNotFoundError(f"{run} has no video: run `scenesense-explore explore ... --video`")


def _fit(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Pad (white) or crop ``frame`` to ``size`` (height, width)."""
    h, w = size
    out = np.full((h, w, 3), 255, np.uint8)
    fh, fw = min(h, frame.shape[0]), min(w, frame.shape[1])
    out[:fh, :fw] = frame[:fh, :fw]
    return out


class EpisodeVideo:
    """An ``on_step`` callback for ``run_episode``: a frame every ``frame_period_s`` of
    simulated time, streamed to a ``VideoWriter``."""

    def __init__(
        self, path: str | Path, time_limit_s: float, config: VideoConfig | None = None
    ) -> None:
        self.config = config or VideoConfig()
        self.writer = VideoWriter(path, self.config.fps)
        self.time_limit_s = time_limit_s
        self.next_s = 0.0
        self.times: list[float] = []
        self.coverage: list[float] = []

    def __call__(self, env) -> None:
        if env.sim_time + 1e-9 < self.next_s:
            return
        if "truth" not in env.overlays:
            env.overlays["truth"] = truth_columns(env)
        self.times.append(env.sim_time)
        self.coverage.append(env.coverage.fraction)
        frame = self.compose(env)
        while env.sim_time + 1e-9 >= self.next_s:  # one frame per period, even after a jump
            self.writer.write(frame)
            self.next_s += self.config.frame_period_s

    def compose(self, env) -> np.ndarray:
        picture = env.picture(self.config.pixels_per_voxel)
        strip = coverage_strip(
            picture.shape[1],
            self.config.strip_height_px,
            self.times,
            self.coverage,
            self.time_limit_s,
            env.house.name,
        )
        return np.concatenate([picture, strip], axis=0)

    def close(self) -> Path:
        return self.writer.close()


def truth_columns(env) -> np.ndarray:
    """(N, 2) world xy of the true obstacle columns in the robot's height band."""
    gt = env.house.ground_truth
    k0 = gt.floor_layer + 1
    k1 = int(np.ceil((env.robot_config.height - gt.origin[2]) / gt.voxel_size))
    ij = np.argwhere(gt.occupancy[:, :, k0 : max(k1, k0 + 1)].any(axis=2))
    return gt.origin[:2] + (ij + 0.5) * gt.voxel_size


LEGEND = (
    "free",
    "occupied",
    "unknown",
    "truth",
    "frontier",
    "trajectory",
    "path",
    "goal",
    "robot",
    "predicted",
)


def coverage_strip(
    width: int,
    height: int,
    times: list[float],
    coverage: list[float],
    time_limit_s: float,
    title: str,
) -> np.ndarray:
    """(height, width, 3) strip: a legend line, the time and coverage, and coverage over
    simulated time so far (dotted lines at the reported levels)."""
    from PIL import Image, ImageDraw

    img = Image.new("RGB", (width, height), (255, 255, 255))
    draw = ImageDraw.Draw(img)
    x, y = 4, 2
    for name in LEGEND:
        item = 17 + round(draw.textlength(name))
        if x + item > width:  # wrap the legend
            x, y = 4, y + 13
        draw.rectangle([x, y + 2, x + 8, y + 10], fill=COLORS[name], outline=(120, 120, 120))
        draw.text((x + 11, y), name, fill=(40, 40, 40))
        x += item
    t, c = (times[-1], coverage[-1]) if times else (0.0, 0.0)
    draw.text((4, y + 14), f"{title}   t = {t:5.1f} s   coverage {c:5.1%}", fill=(20, 20, 20))
    top, bottom, left, right = y + 30, height - 6, 4, width - 4
    draw.rectangle([left, top, right, bottom], outline=(160, 160, 160))

    def to_px(ts, cs):
        px = left + (np.asarray(ts) / time_limit_s) * (right - left)
        py = bottom - np.asarray(cs) * (bottom - top)
        return list(zip(px.tolist(), py.tolist(), strict=True))

    for level in COVERAGE_LEVELS:
        y = bottom - level * (bottom - top)
        for xs in range(left, right, 6):
            draw.line([xs, y, xs + 2, y], fill=(170, 170, 170))
    if len(times) > 1:
        draw.line(to_px(times, coverage), fill=(31, 119, 180), width=2)
    return np.asarray(img)


def side_by_side_video(
    videos: list[str | Path], titles: list[str], out: str | Path, fps: int | None = None
) -> Path:
    """Videos next to each other, each under its title; a shorter one holds its last frame."""
    from PIL import Image, ImageDraw

    clips = [read_video(v) for v in videos]
    n = max(len(c) for c in clips)
    height = max(c.shape[1] for c in clips)
    heads = []
    for clip, title in zip(clips, titles, strict=True):
        head = Image.new("RGB", (clip.shape[2], 16), (255, 255, 255))
        ImageDraw.Draw(head).text((4, 2), title, fill=(20, 20, 20))
        heads.append(np.asarray(head))
    rate = fps or json.loads(_info_path(Path(videos[0])).read_text())["fps"]
    writer = VideoWriter(out, rate)
    gap = np.full((height + 16, 6, 3), 255, np.uint8)
    for i in range(n):
        parts = []
        for clip, head in zip(clips, heads, strict=True):
            frame = _fit(clip[min(i, len(clip) - 1)], (height, clip.shape[2]))
            parts += [np.concatenate([head, frame], axis=0), gap]
        writer.write(np.concatenate(parts[:-1], axis=1))
    return writer.close()
