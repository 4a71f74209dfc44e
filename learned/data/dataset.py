"""The demonstration dataset on disk (HDF5, one file per split; schema in docs/dataset.md):
writing episodes atomically, and opening a file with validation so that a missing, truncated
or wrong-version file, or a field of the wrong shape or dtype, is one clear error.
"""

from __future__ import annotations

import contextlib
import json
import os
from pathlib import Path

import h5py
import numpy as np

from perception.errors import UserError

SCHEMA_VERSION = 2
# Versions this code reads: 1 (paper track only, no patterns or object fields; read as the
# paper track with plain bins) and 2.
READABLE_VERSIONS = (1, 2)
SPLITS = ("train", "test1", "test2", "test3", "test4")
TRACKS = ("paper", "conjunction")

# name: (dtype kind, shape; "R" = resolution, "N" = number of bins, ints are fixed), required
EPISODE_FIELDS = {
    "query_frame": ("u1", ("R", "R", 3), True),
    "human_frames": ("u1", (3, "R", "R", 3), False),
    "robot_frames": ("u1", (3, "R", "R", 3), False),
    "bins_pose": ("f8", ("N", 3), True),  # x, y, yaw of each bin (world)
    "bins_size": ("f8", ("N", 3), True),  # outer length, width, height
    "bins_rgba": ("f8", ("N", 4), True),
    "bins_shape": ("S", ("N",), True),
    "bins_pattern": ("S", ("N",), True),  # schema 2
    "object_pose": ("f8", (3,), True),  # schema 2: x, y, yaw of the held object at the start
    "object_size": ("f8", (3,), True),  # schema 2: box (x, y, z) or cylinder (diameter, -, height)
    "object_rgba": ("f8", (4,), True),  # schema 2
    "object_shape": ("S", (1,), True),  # schema 2: "box" or "cylinder"
    "target_centre_W": ("f8", (3,), True),  # centre of the target bin's top
    "place_W": ("f8", (3,), True),  # grasp-centre place position
    "grid_cell": ("i8", (2,), True),  # (row, column) of target_centre_W in the query image
    "robot_camera_K": ("f8", (3, 3), True),
    "robot_camera_X_WC": ("f8", (4, 4), True),
    "human_camera_K": ("f8", (3, 3), False),
    "human_camera_X_WC": ("f8", (4, 4), False),
}
EPISODE_ATTRS = ("task_id", "scene_index", "scene_seed", "target_index", "augmentation", "task_appearance")
FILE_ATTRS = ("schema_version", "split", "resolution", "grid_size", "seed", "num_tasks", "scenes_per_task")
# Schema 2's additions: fields a version-1 file lacks, and the file attribute `track`.
_VERSION_2_FIELDS = ("bins_pattern", "object_pose", "object_size", "object_rgba", "object_shape")
_VERSION_2_ATTRS = ("track",)
# Set on a shard of a split (make-demos --shard K/N) until make-demos --merge joins them.
_OPTIONAL_ATTRS = ("shard",)


class DatasetError(UserError):
    """A dataset file that cannot be used; the message names the file and the field."""


@contextlib.contextmanager
def _atomic_split_file(path: Path, file_attrs: dict):
    """Yields the "episodes" group of a new file written under a temporary name and renamed
    into place on success, so a reader never sees a half-written file."""
    path = Path(path)
    temporary = path.with_name(path.name + ".tmp")
    with h5py.File(temporary, "w") as file:
        for key, value in file_attrs.items():
            file.attrs[key] = value
        yield file.create_group("episodes")
    os.replace(temporary, path)


def write_episodes(path: Path, episodes: list[dict], file_attrs: dict) -> None:
    """Writes episodes (dicts of EPISODE_FIELDS and EPISODE_ATTRS, plus "id") to `path`."""
    with _atomic_split_file(path, file_attrs) as group:
        for episode in episodes:
            _write_episode(group.create_group(f"{episode['id']:06d}"), episode)


def _write_episode(group: h5py.Group, episode: dict) -> None:
    for name, (kind, _, required) in EPISODE_FIELDS.items():
        if name not in episode:
            if required:
                raise KeyError(f"episode {episode['id']} lacks required field '{name}'")
            continue
        value = episode[name]
        if kind == "S":
            group.create_dataset(name, data=np.array([str(v).encode() for v in value]))
        elif kind == "u1" and np.ndim(value) >= 3:
            group.create_dataset(name, data=np.asarray(value, np.uint8), compression="lzf", chunks=True)
        else:
            group.create_dataset(name, data=np.asarray(value, dtype=kind))
    for name in EPISODE_ATTRS:
        value = episode[name]
        group.attrs[name] = json.dumps(value) if isinstance(value, (dict, list)) else value


def merge_files(parts: list[Path], path: Path, file_attrs: dict) -> None:
    """Copies the episodes of part files into one file, atomically."""
    with _atomic_split_file(path, file_attrs) as group:
        for part in parts:
            with h5py.File(part, "r") as source:
                for name in source["episodes"]:
                    source.copy(source["episodes"][name], group, name=name)


class DemoDataset:
    """An opened, validated split. Episodes load one by one (`episode(i)`), by index."""

    def __init__(self, path: Path, file: h5py.File):
        self.path = path
        self._file = file
        self.attrs = {key: _plain(file.attrs[key]) for key in FILE_ATTRS + _VERSION_2_ATTRS + _OPTIONAL_ATTRS
                      if key in file.attrs}
        self.attrs.setdefault("track", "paper")
        self.episode_names = sorted(file["episodes"])

    def __len__(self) -> int:
        return len(self.episode_names)

    def attribute(self, name: str) -> list:
        """One attribute (EPISODE_ATTRS) of every episode, without reading their frames."""
        return [_plain(self._file["episodes"][episode].attrs[name]) for episode in self.episode_names]

    def field(self, name: str) -> np.ndarray:
        """One fixed-shape field (e.g. "target_centre_W") of every episode, stacked, without
        reading their frames."""
        return np.stack([self._file["episodes"][episode][name][()] for episode in self.episode_names])

    def fields_of(self, index: int, names: tuple[str, ...]) -> dict:
        """Some fields of one episode, without its frames (absent ones are left out)."""
        group = self._file["episodes"][self.episode_names[index]]
        values = {}
        for name in names:
            if name in group:
                value = group[name][()]
                values[name] = [v.decode() for v in value] if EPISODE_FIELDS[name][0] == "S" else value
        return values

    def has_field(self, name: str) -> np.ndarray:
        """Whether each episode holds the (optional) field `name`, without reading it."""
        return np.array([name in self._file["episodes"][episode] for episode in self.episode_names])

    def fields(self, index: int, names: tuple[str, ...]) -> dict:
        """The fields `names` of one episode that it holds, without its other fields or checks."""
        group = self._file["episodes"][self.episode_names[index]]
        return {name: group[name][()] for name in names if name in group}

    def episode(self, index: int) -> dict:
        group = self._file["episodes"][self.episode_names[index]]
        episode = {"id": int(self.episode_names[index])}
        for name, (kind, _, _) in EPISODE_FIELDS.items():
            if name in group:
                value = group[name][()]
                episode[name] = [v.decode() for v in value] if kind == "S" else value
        if "bins_pattern" not in episode:  # a version-1 file: plain bins
            episode["bins_pattern"] = ["plain"] * len(episode["bins_shape"])
        for name in EPISODE_ATTRS:
            value = _plain(group.attrs[name])
            episode[name] = json.loads(value) if name == "task_appearance" else value
        _check_values(self.path, episode, int(self._file.attrs["grid_size"]))
        return episode

    def close(self) -> None:
        self._file.close()

    def __enter__(self):
        return self

    def __exit__(self, *_):
        self.close()


def open_dataset(path: str | Path) -> DemoDataset:
    """Opens a split and checks its schema version and every episode's fields."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: no such dataset file")
    try:
        file = h5py.File(path, "r")
    except OSError as error:
        raise DatasetError(f"{path}: not a readable HDF5 file (truncated or corrupt?): {error}") from None
    try:
        _validate(path, file)
    except DatasetError:
        file.close()
        raise
    except (OSError, KeyError, RuntimeError) as error:
        file.close()
        raise DatasetError(f"{path}: unreadable content ({error})") from None
    return DemoDataset(path, file)


def _validate(path: Path, file: h5py.File) -> None:
    for key in FILE_ATTRS:
        if key not in file.attrs:
            raise DatasetError(f"{path}: missing file attribute '{key}'")
    version = int(file.attrs["schema_version"])
    if version not in READABLE_VERSIONS:
        raise DatasetError(f"{path}: schema_version {version}; this code reads versions "
                           f"{', '.join(map(str, READABLE_VERSIONS))}: regenerate the split with make-demos")
    if version >= 2:
        for key in _VERSION_2_ATTRS:
            if key not in file.attrs:
                raise DatasetError(f"{path}: missing file attribute '{key}'")
        track = _plain(file.attrs["track"])
        if track not in TRACKS:
            raise DatasetError(f"{path}: file attribute 'track' is {track!r}; expected one of {', '.join(TRACKS)}")
    if "episodes" not in file or len(file["episodes"]) == 0:
        raise DatasetError(f"{path}: field 'episodes' is missing or empty")
    resolution = int(file.attrs["resolution"])
    if not 32 <= resolution <= 512:
        raise DatasetError(f"{path}: file attribute 'resolution' is {resolution} px; splits are 32-512 px")
    grid_size = int(file.attrs["grid_size"])
    if not 1 <= grid_size <= resolution // 4:
        raise DatasetError(f"{path}: file attribute 'grid_size' is {grid_size}; expected 1-{resolution // 4}")
    split = _plain(file.attrs["split"])
    if split not in SPLITS:
        raise DatasetError(f"{path}: file attribute 'split' is {split!r}; expected one of {', '.join(SPLITS)}")
    for name, group in file["episodes"].items():
        sizes = {"R": resolution}
        for field, (kind, shape, required) in EPISODE_FIELDS.items():
            where = f"{path}: episode {name} field '{field}'"
            if field not in group:
                if required and (version >= 2 or field not in _VERSION_2_FIELDS):
                    raise DatasetError(f"{where} is missing")
                continue
            dataset = group[field]
            if kind == "S":
                if dataset.dtype.kind != "S":
                    raise DatasetError(f"{where} has dtype {dataset.dtype}, expected bytes")
            elif dataset.dtype.str[1:] != kind:
                raise DatasetError(f"{where} has dtype {dataset.dtype}, expected {np.dtype(kind)}")
            if len(dataset.shape) != len(shape):
                raise DatasetError(f"{where} has shape {dataset.shape}, expected {shape}")
            for actual, expected in zip(dataset.shape, shape):
                if isinstance(expected, int):
                    ok = actual == expected
                else:
                    ok = sizes.setdefault(expected, actual) == actual
                if not ok:
                    raise DatasetError(f"{where} has shape {dataset.shape}, expected {shape} with {sizes}")
        for attribute in EPISODE_ATTRS:
            if attribute not in group.attrs:
                raise DatasetError(f"{path}: episode {name} lacks attribute '{attribute}'")


# The labels and geometry every label is recomputed from: finite numbers, in range. Checked as
# each episode is read (reading them all when a file opens would double its opening time).
_FINITE_FIELDS = ("bins_pose", "bins_size", "target_centre_W", "place_W", "robot_camera_K", "robot_camera_X_WC")


def _check_values(path: Path, episode: dict, grid_size: int) -> None:
    name = f"{episode['id']:06d}"
    for field in _FINITE_FIELDS:
        if not np.all(np.isfinite(episode[field])):
            raise DatasetError(f"{path}: episode {name} field '{field}' holds non-finite values")
    bins = len(episode["bins_pose"])
    target = episode["target_index"]
    if not isinstance(target, int) or not 0 <= target < bins:
        raise DatasetError(f"{path}: episode {name} attribute 'target_index' is {target!r}; the scene has {bins} bins")
    cell = np.asarray(episode["grid_cell"])
    if np.any(cell < 0) or np.any(cell >= grid_size):
        raise DatasetError(f"{path}: episode {name} field 'grid_cell' is {cell.tolist()}; cells are 0-{grid_size - 1}")


def _plain(value):
    if isinstance(value, bytes):
        return value.decode()
    if isinstance(value, np.generic):
        return value.item()
    return value
