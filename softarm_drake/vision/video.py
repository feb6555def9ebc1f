"""Video files of the cameras' frames (``simulate --camera-video``; the
input of ``camera serve --video``)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

#: lossless, so a served video gives the tracker exactly the rendered pixels
CODEC, SUFFIX = "FFV1", ".mkv"


class VideoRecorder:
    """Writes every frame set into ``<folder>/<camera>_trialNN.mkv``, one
    file per camera and trial, at ``fps`` (the camera's frame rate)."""

    def __init__(self, folder: Path, names: list[str], fps: float):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.names = list(names)
        self.fps = float(fps)
        self.trial = 0
        self._writers: list = []
        self.files: list[str] = []

    def new_trial(self) -> None:
        self.close()
        self.trial += 1

    def write(self, images: list[np.ndarray], record=None) -> None:
        """One frame set (``record``, what the tracker found, is not needed here)."""
        if not self._writers:
            if self.trial == 0:
                self.trial = 1
            for name, img in zip(self.names, images, strict=True):
                path = self.folder / f"{name}_trial{self.trial:02d}{SUFFIX}"
                h, w = img.shape[:2]
                writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*CODEC), self.fps, (w, h))
                if not writer.isOpened():
                    raise RuntimeError(f"cannot write video {path} ({CODEC})")
                self._writers.append(writer)
                self.files.append(path.name)
        for writer, img in zip(self._writers, images, strict=True):
            writer.write(cv2.cvtColor(img[..., :3], cv2.COLOR_RGB2BGR))

    def close(self) -> None:
        for writer in self._writers:
            writer.release()
        self._writers = []


class FrameTee:
    """Several frame sinks behind the tracker's one ``frame_sink``."""

    def __init__(self, sinks):
        self.sinks = [s for s in sinks if s is not None]

    def new_trial(self) -> None:
        for s in self.sinks:
            s.new_trial()

    def write(self, images, record=None) -> None:
        for s in self.sinks:
            s.write(images, record)
