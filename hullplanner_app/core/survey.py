"""A sonar survey: frames of a profiling sonar with the vehicle's navigation poses.

Frame geometry (hull frame, metres and radians): the vehicle heading ``yaw`` is
measured from +x towards +y; the sonar head's ``pitch`` tilts the boresight up
(+) or down (-). A frame is a horizontal fan of beams across ``fov`` around the
boresight; each beam holds echo intensity (0-255) against range in ``n_bins``
equal bins over the range window.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from hullplanner_app.core.atomic import atomic_write
from hullplanner_app.core.errors import InputError
from hullplanner_app.core.geometry import PointCloud

SURVEY_FORMAT = "hullplanner-survey"
SURVEY_VERSION = 1
FRAMES_FILE = "frames.npz"
CLOUD_FILE = "cloud.ply"
GROUND_TRUTH_FILE = "ground_truth.ply"
MANIFEST_FILE = "survey.json"

# Truth labels of simulated points: a component id, or one of these noise kinds:
SPECKLE, SECOND_RETURN, WATER_COLUMN, SEAFLOOR = 200, 201, 202, 203
MAX_COMPONENTS = 200  # component ids are 0..199; noise kinds start at 200
NOISE_NAMES = {SPECKLE: "noise:speckle", SECOND_RETURN: "noise:second-return",
               WATER_COLUMN: "noise:water-column", SEAFLOOR: "noise:seafloor"}


@dataclass(frozen=True)
class SonarConfig:
    """A DIDSON-like imaging sonar used as a profiler (concentrator lens)."""

    n_beams: int = 96
    fov_deg: float = 28.8  # fan width in heading
    vertical_beam_deg: float = 1.0  # narrow vertical beam of the concentrator lens
    range_min_m: float = 1.0  # range window start
    range_max_m: float = 10.0  # range window end
    n_bins: int = 256

    @property
    def bin_size_m(self) -> float:
        return (self.range_max_m - self.range_min_m) / self.n_bins

    def beam_azimuths(self) -> np.ndarray:
        """Beam centre angles in radians, port (+) to starboard (-) of the boresight."""
        half = np.radians(self.fov_deg) / 2
        return np.linspace(half, -half, self.n_beams)

    def bin_ranges(self) -> np.ndarray:
        return self.range_min_m + (np.arange(self.n_bins) + 0.5) * self.bin_size_m

    @classmethod
    def from_dict(cls, data: dict) -> "SonarConfig":
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


def beam_directions(yaw: np.ndarray, pitch: np.ndarray, azimuth: np.ndarray, elevation: np.ndarray | float = 0.0) -> np.ndarray:
    """Unit world directions (..., 3) of beams; all arguments broadcast together."""
    yaw, pitch, azimuth, elevation = np.broadcast_arrays(yaw, pitch, azimuth, elevation)
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    bore = np.stack([cp * cy, cp * sy, sp], -1)
    left = np.stack([-sy, cy, np.zeros_like(cy)], -1)
    up = np.stack([-sp * cy, -sp * sy, cp], -1)
    ce, se, ca, sa = np.cos(elevation), np.sin(elevation), np.cos(azimuth), np.sin(azimuth)
    return (ce * ca)[..., None] * bore + (ce * sa)[..., None] * left + se[..., None] * up


@dataclass
class Survey:
    """Frames (F) with poses; ``intensity`` is (F, n_beams, n_bins) uint8.

    ``nav_pose`` (F, 4: x, y, z, yaw) is what the vehicle's navigation believed and
    places the points; ``true_pose`` is known only for simulated surveys.
    """

    sonar: SonarConfig
    time_s: np.ndarray
    nav_pose: np.ndarray
    pitch_rad: np.ndarray
    intensity: np.ndarray
    true_pose: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return len(self.time_s)

    def extract_points(self, min_intensity: int, frames: slice | np.ndarray | None = None) -> PointCloud:
        """Points from every bin at or above ``min_intensity``, placed with the
        navigation pose along the beam centre; attributes say where each came from."""
        idx = np.arange(self.n_frames)[frames] if frames is not None else np.arange(self.n_frames)
        chunks = []
        for start in range(0, len(idx), 512):
            part = idx[start:start + 512]
            f, b, k = np.nonzero(self.intensity[part] >= min_intensity)
            f = part[f]
            chunks.append((f, b, k))
        f, b, k = (np.concatenate(c) for c in zip(*chunks)) if chunks else (np.zeros(0, int),) * 3
        pose = self.nav_pose[f]
        dirs = beam_directions(pose[:, 3], self.pitch_rad[f], self.sonar.beam_azimuths()[b])
        r = self.sonar.bin_ranges()[k]
        points = pose[:, :3] + r[:, None] * dirs
        attrs = {
            "intensity": self.intensity[f, b, k],
            "frame": f.astype(np.int32),
            "beam": b.astype(np.int16),
            "bin": k.astype(np.int16),
            "sensor": pose[:, :3].astype(np.float32),
        }
        return PointCloud(points, attrs)

    # -- files --------------------------------------------------------------
    def save(self, folder: str | os.PathLike, extra_manifest: dict | None = None, compress: bool = False) -> Path:
        """Write ``survey.json`` and ``frames.npz`` into ``folder`` (atomically each)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {"time_s": self.time_s, "nav_pose": self.nav_pose, "pitch_rad": self.pitch_rad,
                  "intensity": self.intensity}
        if self.true_pose is not None:
            arrays["true_pose"] = self.true_pose
        with atomic_write(folder / FRAMES_FILE) as fh:
            (np.savez_compressed if compress else np.savez)(fh, **arrays)
        manifest = {
            "format": SURVEY_FORMAT,
            "version": SURVEY_VERSION,
            "frames": self.n_frames,
            "sonar": asdict(self.sonar),
            "frames_file": FRAMES_FILE,
            **self.meta,
            **(extra_manifest or {}),
        }
        with atomic_write(folder / MANIFEST_FILE, "w") as fh:
            json.dump(manifest, fh, indent=2, default=json_default)
        return folder / MANIFEST_FILE

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Survey":
        """Read a survey folder (or its ``survey.json``); refuse damaged or newer ones."""
        manifest_path = Path(path)
        if manifest_path.is_dir():
            manifest_path = manifest_path / MANIFEST_FILE
        manifest = read_manifest(manifest_path)
        frames_path = manifest_path.parent / safe_name(manifest.get("frames_file", FRAMES_FILE), manifest_path)
        try:
            with np.load(frames_path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except FileNotFoundError:
            raise InputError("does not exist (the survey's frames are missing)", frames_path) from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
            raise InputError(f"is damaged and cannot be read ({exc})", frames_path) from None
        missing = {"time_s", "nav_pose", "pitch_rad", "intensity"} - set(arrays)
        if missing:
            raise InputError(f"lacks the arrays {', '.join(sorted(missing))}", frames_path)
        sonar = SonarConfig.from_dict(manifest.get("sonar", {}))
        n = len(arrays["time_s"])
        if arrays["intensity"].shape != (n, sonar.n_beams, sonar.n_bins) or arrays["nav_pose"].shape != (n, 4):
            raise InputError("has frame arrays whose shapes do not match the survey's sonar settings", frames_path)
        meta = {k: v for k, v in manifest.items() if k not in {"format", "version", "frames", "sonar", "frames_file"}}
        meta["folder"] = str(manifest_path.parent)
        return cls(sonar, arrays["time_s"], arrays["nav_pose"], arrays["pitch_rad"], arrays["intensity"],
                   arrays.get("true_pose"), meta)


def read_manifest(manifest_path: Path) -> dict:
    if not manifest_path.exists():
        raise InputError("does not exist", manifest_path)
    try:
        manifest = json.loads(manifest_path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"is not a readable survey manifest ({exc.__class__.__name__})", manifest_path) from None
    if not isinstance(manifest, dict) or manifest.get("format") != SURVEY_FORMAT:
        raise InputError("is not a HullPlanner survey manifest", manifest_path)
    version = manifest.get("version")
    if not isinstance(version, int):
        raise InputError("has no valid format version", manifest_path)
    if version > SURVEY_VERSION:
        raise InputError(f"was written by a newer HullPlanner (survey format {version}; this one reads up to "
                         f"{SURVEY_VERSION}); update the app", manifest_path)
    return manifest


def safe_name(name: object, manifest_path: Path) -> str:
    """A file name inside the survey folder; anything pointing elsewhere is refused."""
    if not isinstance(name, str) or not name or Path(name).name != name or name in {".", ".."}:
        raise InputError(f"names a file outside its folder ({name!r}), which is refused", manifest_path)
    return name


def json_default(obj):
    """JSON for numpy scalars, arrays and paths."""
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"not JSON serialisable: {type(obj)}")
