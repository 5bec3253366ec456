"""A sonar survey: frames of an imaging sonar with the vehicle's navigation poses.

Frame geometry (hull frame, metres and radians; x, y horizontal, z up). A frame
is placed by the pose of the sonar head, world-from-sonar, in one of two forms:

- compact (the simulator's): the vehicle heading ``yaw`` measured from +x towards
  +y and the sonar head's ``pitch`` tilting the boresight up (+) or down (-); the
  beams are a uniform horizontal fan across ``fov`` and the bins are ``n_bins``
  equal bins over the range window;
- full (an imported recording's): ``sonar_pose`` per frame (position and rotation
  quaternion, world-from-sonar), the message's own ``beam_vectors`` (unit
  directions in the sonar frame) and ``bin_ranges_m`` (bin centres).

The sonar frame is that of marine_acoustic_msgs/ProjectedSonarImage: Z along the
boresight, X up (normal to the fan), Y to starboard. The compact form is turned
into the full one (``sonar_frames``, ``beam_unit_vectors``, ``ranges_m``), so
points are extracted in one way: point = sonar position + range * (R @ beam).
Each beam holds echo intensity (0-255) against range. docs/survey_format.md
describes the folder and its arrays.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import numpy as np

from hullplanner_app.core.base.atomic import atomic_write
from hullplanner_app.core.base.errors import InputError
from hullplanner_app.core.base.geometry import PointCloud

SURVEY_FORMAT = "hullplanner-survey"
SURVEY_VERSION = 2  # 2: full sonar poses, beam vectors, bin ranges, a separate intensity.npy
FRAMES_FILE = "frames.npz"
INTENSITY_FILE = "intensity.npy"  # version 2: the intensity cube on its own, read memory-mapped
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


# Axes of the sonar frame (columns: sonar X up, Y starboard, Z boresight) in a
# vehicle frame x forward, y left (port), z up (REP-103 FLU), sonar looking ahead
FLU_FROM_SONAR = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def compact_rotations(yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """World-from-sonar rotation matrices (F, 3, 3) of the compact form: heading
    ``yaw`` about z, then the boresight tilted up by ``pitch``."""
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    bore = np.stack([cp * cy, cp * sy, sp], -1)
    right = np.stack([sy, -cy, np.zeros_like(cy)], -1)
    up = np.stack([-sp * cy, -sp * sy, cp], -1)
    return np.stack([up, right, bore], -1)  # columns: sonar X, Y, Z


def fan_beam_vectors(azimuth: np.ndarray, elevation: np.ndarray | float = 0.0) -> np.ndarray:
    """Unit beam directions (B, 3) in the sonar frame of a fan at ``azimuth``
    (radians, + to port) and ``elevation`` (+ up), as beam_directions has them."""
    azimuth, elevation = np.broadcast_arrays(np.asarray(azimuth, float), np.asarray(elevation, float))
    ce = np.cos(elevation)
    return np.stack([np.sin(elevation), -ce * np.sin(azimuth), ce * np.cos(azimuth)], -1)


def beam_azimuths_of(vectors: np.ndarray) -> np.ndarray:
    """Azimuth (radians, + to port) of sonar-frame beam vectors, as sonar_image_proc reads them."""
    return np.arctan2(-vectors[:, 1], np.hypot(vectors[:, 0], vectors[:, 2]))


@dataclass
class Survey:
    """Frames (F) with poses; ``intensity`` is (F, n_beams, n_bins) uint8.

    ``nav_pose`` (F, 4: x, y, z, yaw) is what the vehicle's navigation believed;
    with ``pitch_rad`` it places the points of a compact survey. ``sonar_pose``
    (F, 7: x, y, z, qx, qy, qz, qw; world-from-sonar, scalar-last quaternion),
    when present, places them instead, with ``beam_vectors`` (n_beams, 3) and
    ``bin_ranges_m`` (n_bins,); nav_pose and pitch_rad then only describe the
    vehicle (its position and heading, the boresight's elevation).
    ``true_pose`` is known only for simulated surveys.
    """

    sonar: SonarConfig
    time_s: np.ndarray
    nav_pose: np.ndarray
    pitch_rad: np.ndarray
    intensity: np.ndarray
    true_pose: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    sonar_pose: np.ndarray | None = None
    beam_vectors: np.ndarray | None = None
    bin_ranges_m: np.ndarray | None = None

    @property
    def n_frames(self) -> int:
        return len(self.time_s)

    @property
    def full_form(self) -> bool:
        return self.sonar_pose is not None

    def sonar_frames(self, idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 3) and world-from-sonar rotations (n, 3, 3) of frames ``idx``."""
        if self.sonar_pose is not None:
            from scipy.spatial.transform import Rotation

            pose = np.asarray(self.sonar_pose[idx], np.float64)
            rot = Rotation.from_quat(pose[:, 3:]).as_matrix() if len(pose) else np.zeros((0, 3, 3))
            return pose[:, :3], rot
        pose = np.asarray(self.nav_pose[idx], np.float64)
        return pose[:, :3], compact_rotations(pose[:, 3], np.asarray(self.pitch_rad[idx], np.float64))

    def beam_unit_vectors(self) -> np.ndarray:
        """Beam directions (n_beams, 3) in the sonar frame."""
        if self.beam_vectors is not None:
            return np.asarray(self.beam_vectors, np.float64)
        return fan_beam_vectors(self.sonar.beam_azimuths())

    def ranges_m(self) -> np.ndarray:
        """Range of each bin's centre (n_bins,), metres."""
        return np.asarray(self.bin_ranges_m, np.float64) if self.bin_ranges_m is not None else self.sonar.bin_ranges()

    def extract_points(self, min_intensity: int, frames: slice | np.ndarray | None = None) -> PointCloud:
        """Points from every bin at or above ``min_intensity``, placed with the sonar
        pose along the beam centre (point = sonar position + range * R @ beam);
        attributes say where each came from (``sensor`` is the sonar head)."""
        idx = np.arange(self.n_frames)[frames] if frames is not None else np.arange(self.n_frames)
        beams, ranges = self.beam_unit_vectors(), self.ranges_m()
        parts = {"points": [], "intensity": [], "frame": [], "beam": [], "bin": [], "sensor": []}
        for start in range(0, len(idx), 512):  # the intensity may be memory-mapped: a chunk at a time
            part = idx[start:start + 512]
            block = np.asarray(self.intensity[part])
            _release(self.intensity)
            flat = np.flatnonzero(block >= min_intensity)  # (faster than a 3-D nonzero)
            fl, rest = np.divmod(flat, block.shape[1] * block.shape[2])
            b, k = np.divmod(rest, block.shape[2])
            position, rotation = self.sonar_frames(part)
            dirs = np.einsum("nij,nj->ni", rotation[fl], beams[b])
            parts["points"].append(position[fl] + ranges[k][:, None] * dirs)
            parts["intensity"].append(block[fl, b, k])
            parts["frame"].append(part[fl].astype(np.int32))
            parts["beam"].append(b.astype(np.int16))
            parts["bin"].append(k.astype(np.int16))
            parts["sensor"].append(position[fl].astype(np.float32))
        if not parts["points"]:
            empty = {"points": np.zeros((0, 3)), "intensity": np.zeros(0, np.asarray(self.intensity[:0]).dtype),
                     "frame": np.zeros(0, np.int32), "beam": np.zeros(0, np.int16), "bin": np.zeros(0, np.int16),
                     "sensor": np.zeros((0, 3), np.float32)}
            parts = {k: [v] for k, v in empty.items()}
        out = {k: np.concatenate(v) for k, v in parts.items()}
        return PointCloud(out.pop("points"), out)

    # -- files --------------------------------------------------------------
    def save(self, folder: str | os.PathLike, extra_manifest: dict | None = None, compress: bool = False,
             separate_intensity: bool = False) -> Path:
        """Write ``survey.json`` and ``frames.npz`` (and, with ``separate_intensity``,
        ``intensity.npy``) into ``folder``, atomically each, the manifest last."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        arrays = {"time_s": self.time_s, "nav_pose": self.nav_pose, "pitch_rad": self.pitch_rad}
        if not separate_intensity:
            arrays["intensity"] = self.intensity
        for name in ("true_pose", "sonar_pose", "beam_vectors", "bin_ranges_m"):
            if getattr(self, name) is not None:
                arrays[name] = getattr(self, name)
        with atomic_write(folder / FRAMES_FILE) as fh:
            (np.savez_compressed if compress else np.savez)(fh, **arrays)
        target = folder / INTENSITY_FILE
        if separate_intensity and not (isinstance(self.intensity, np.memmap) and self.intensity.filename
                                       and Path(self.intensity.filename).resolve() == target.resolve()):
            with atomic_write(target) as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(self.intensity), allow_pickle=False)
        v2 = separate_intensity or self.full_form
        manifest = {
            "format": SURVEY_FORMAT,
            "version": SURVEY_VERSION if v2 else 1,  # a compact survey stays readable by older versions
            "frames": self.n_frames,
            "sonar": asdict(self.sonar),
            "frames_file": FRAMES_FILE,
            **({"intensity_file": INTENSITY_FILE} if separate_intensity else {}),
            **self.meta,
            **(extra_manifest or {}),
        }
        with atomic_write(folder / MANIFEST_FILE, "w") as fh:
            json.dump(manifest, fh, indent=2, default=json_default)
        return folder / MANIFEST_FILE

    @classmethod
    def load(cls, path: str | os.PathLike) -> "Survey":
        """Read a survey folder (or its ``survey.json``); refuse damaged or newer ones.
        A separate intensity file is memory-mapped, not read into memory."""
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
        if "intensity_file" in manifest:
            intensity_path = manifest_path.parent / safe_name(manifest["intensity_file"], manifest_path)
            try:
                arrays["intensity"] = np.load(intensity_path, mmap_mode="r", allow_pickle=False)
            except FileNotFoundError:
                raise InputError("does not exist (the survey's intensity images are missing)", intensity_path) from None
            except (OSError, ValueError, EOFError) as exc:
                raise InputError(f"is damaged and cannot be read ({exc})", intensity_path) from None
        missing = {"time_s", "nav_pose", "pitch_rad", "intensity"} - set(arrays)
        if missing:
            raise InputError(f"lacks the arrays {', '.join(sorted(missing))}", frames_path)
        sonar = SonarConfig.from_dict(manifest.get("sonar", {}))
        problem = check_arrays(sonar, arrays)
        if problem:
            raise InputError(f"has frame arrays whose shapes do not match the survey's sonar settings ({problem})",
                             frames_path)
        meta = {k: v for k, v in manifest.items()
                if k not in {"format", "version", "frames", "sonar", "frames_file", "intensity_file"}}
        meta["folder"] = str(manifest_path.parent)
        return cls(sonar, arrays["time_s"], arrays["nav_pose"], arrays["pitch_rad"], arrays["intensity"],
                   arrays.get("true_pose"), meta, arrays.get("sonar_pose"), arrays.get("beam_vectors"),
                   arrays.get("bin_ranges_m"))


FULL_FORM_ARRAYS = ("sonar_pose", "beam_vectors", "bin_ranges_m")


def _release(array) -> None:
    """Let the kernel drop the pages of a memory-mapped array read so far: they stay in
    the page cache but leave the process's resident memory, so a pass over a large
    survey holds one chunk, not the whole file."""
    import mmap

    handle = getattr(array, "_mmap", None)
    if handle is not None and hasattr(mmap, "MADV_DONTNEED"):
        try:
            handle.madvise(mmap.MADV_DONTNEED)
        except (OSError, ValueError):
            pass


def check_arrays(sonar: SonarConfig, arrays: dict) -> str | None:
    """What is inconsistent about a survey's frame arrays, or None."""
    n = len(arrays["time_s"])
    if arrays["intensity"].shape != (n, sonar.n_beams, sonar.n_bins):
        return f"intensity is {arrays['intensity'].shape}, expected {(n, sonar.n_beams, sonar.n_bins)}"
    if arrays["nav_pose"].shape != (n, 4):
        return "nav_pose is not (frames, 4)"
    present = [k for k in FULL_FORM_ARRAYS if arrays.get(k) is not None]
    if present and len(present) != len(FULL_FORM_ARRAYS):
        return f"it has {', '.join(present)} without {', '.join(k for k in FULL_FORM_ARRAYS if k not in present)}"
    if present:
        if arrays["sonar_pose"].shape != (n, 7):
            return "sonar_pose is not (frames, 7)"
        if arrays["beam_vectors"].shape != (sonar.n_beams, 3):
            return "beam_vectors is not (beams, 3)"
        if arrays["bin_ranges_m"].shape != (sonar.n_bins,):
            return "bin_ranges_m is not (bins,)"
    return None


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
