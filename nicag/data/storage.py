"""The dataset on disk: one .npz per object experience and a manifest.json, read lazily.

    DIR/manifest.json            format, version, hand, recipe, experiences, order
    DIR/objects/<object>.npz     points, t, q, theta, split, mesh, metric_* arrays

docs/data.md lists every key, array, dtype and shape. Files are written atomically (a
reader never sees half a file); the manifest records each file's sha256, checked when the
file is read and by `validate_dataset`.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import re
import zipfile
from pathlib import Path
from typing import Any, Iterator, Mapping

import numpy as np

from nicag.checksum import mismatch_message, sha256_file, verify
from nicag.data.errors import DatasetError
from nicag.data.experience import GraspExperience, SPLITS

FORMAT_NAME = "nicag-grasp-dataset"
FORMAT_VERSION = 1
EXPERIENCE_FORMAT = "nicag-grasp-experience"
MANIFEST = "manifest.json"
OBJECTS_DIR = "objects"
METRIC_PREFIX = "metric_"
COUPLING_TOLERANCE = 1e-6  # radians
QUATERNION_TOLERANCE = 1e-6  # | |q| - 1 |

# array name -> (dtype kind, shape with "M", "N", "V", "F", "dof" for sizes)
ARRAYS = {
    "points": ("f", ("N", 3)),
    "t": ("f", ("M", 3)),
    "q": ("f", ("M", 4)),
    "theta": ("f", ("M", "dof")),
    "split": ("i", ("M",)),
    "mesh_vertices": ("f", ("V", 3)),
    "mesh_faces": ("i", ("F", 3)),
}
SCALARS = ("format", "version", "name", "seed", "density")


def experience_file_name(name: str, taken: set[str] = frozenset()) -> str:
    """A portable file name for an object ('household/mug_00' -> 'household__mug_00.npz'),
    made unique among `taken` by a short hash of the name."""
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", name.replace("/", "__")).strip("._") or "object"
    file = f"{safe}.npz"
    if file in taken:
        file = f"{safe}-{hashlib.sha256(name.encode()).hexdigest()[:8]}.npz"
    return file


# ---- one experience ------------------------------------------------------------------------
def write_experience(path: str | Path, experience: GraspExperience) -> tuple[str, int]:
    """Write one experience .npz atomically; returns (sha256, size in bytes)."""
    from nicag.io import atomic_path

    g = experience.grasps
    arrays = {
        "format": np.array(EXPERIENCE_FORMAT),
        "version": np.array(FORMAT_VERSION, dtype=np.int64),
        "name": np.array(experience.name),
        "seed": np.array(int(experience.seed), dtype=np.int64),
        "density": np.array(np.nan if experience.density is None else float(experience.density), dtype=np.float64),
        "points": np.asarray(experience.points, dtype=np.float32),
        "t": g.t.detach().cpu().numpy().astype(np.float64),
        "q": g.q.detach().cpu().numpy().astype(np.float64),
        "theta": g.theta.detach().cpu().numpy().astype(np.float64),
        "split": np.asarray(experience.split, dtype=np.int8),
        "mesh_vertices": np.zeros((0, 3)) if experience.mesh_vertices is None else np.asarray(experience.mesh_vertices, dtype=np.float64),
        "mesh_faces": np.zeros((0, 3), dtype=np.int64) if experience.mesh_faces is None else np.asarray(experience.mesh_faces, dtype=np.int64),
    }
    for key, value in experience.metrics.items():
        arrays[METRIC_PREFIX + key] = np.asarray(value)
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, **arrays)
        digest = sha256_file(tmp)
        size = tmp.stat().st_size
    return digest, size


def _load_arrays(path: Path) -> dict[str, np.ndarray]:
    if not path.is_file():
        raise DatasetError(f"{path}: experience file is missing")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as exc:
        raise DatasetError(f"{path}: not a readable .npz (truncated or corrupt): {type(exc).__name__}: {exc}") from None


def check_experience_arrays(arrays: Mapping[str, np.ndarray], dof: int | None = None, couplings=(),
                            points: int | None = None) -> list[str]:
    """Problems with the arrays of one experience file (empty list when it is sound)."""
    problems = []
    missing = [k for k in (*SCALARS, *ARRAYS) if k not in arrays]
    if missing:
        return [f"missing arrays {', '.join(missing)}"]
    if str(arrays["format"]) != EXPERIENCE_FORMAT:
        problems.append(f"format is {str(arrays['format'])!r}, not {EXPERIENCE_FORMAT!r}")
    if int(arrays["version"]) > FORMAT_VERSION:
        problems.append(f"format version {int(arrays['version'])} is newer than this nicag reads ({FORMAT_VERSION})")
    sizes: dict[str, int] = {}
    if dof is not None:
        sizes["dof"] = int(dof)
    for key, (kind, shape) in ARRAYS.items():
        value = arrays[key]
        if value.dtype.kind not in (kind, "u" if kind == "i" else kind):
            problems.append(f"{key} has dtype {value.dtype}, expected {'float' if kind == 'f' else 'integer'}")
            continue
        if value.ndim != len(shape):
            problems.append(f"{key} has shape {value.shape}, expected {_shape_text(shape)}")
            continue
        for size, symbol in zip(value.shape, shape):
            if isinstance(symbol, int):
                ok = size == symbol
            else:
                ok = sizes.setdefault(symbol, size) == size
            if not ok:
                expected = _shape_text(tuple(sizes.get(s, s) if isinstance(s, str) else s for s in shape))
                what = "joint angles for a hand of dof " + str(dof) if symbol == "dof" else "expected " + expected
                problems.append(f"{key} has shape {value.shape}: {what}")
                break
        if kind == "f" and not np.isfinite(value).all():
            problems.append(f"{key} contains NaN or inf")
    m = sizes.get("M")
    for key, value in arrays.items():
        if key.startswith(METRIC_PREFIX) and m is not None and value.shape != (m,):
            problems.append(f"{key} has shape {value.shape}, expected ({m},)")
    if points is not None and "N" in sizes and sizes["N"] != points:
        problems.append(f"points has {sizes['N']} points, the manifest says {points}")
    if not problems:
        if len(arrays["split"]) and not np.isin(arrays["split"], (0, 1, 2)).all():
            problems.append("split labels must be 0 (train), 1 (val) or 2 (test)")
        norms = np.linalg.norm(arrays["q"], axis=1)
        if len(norms) and np.abs(norms - 1).max() > QUATERNION_TOLERANCE:
            problems.append(f"q holds quaternions that are not unit (|q| up to {norms.max():.6g})")
        faces = arrays["mesh_faces"]
        if len(faces) and (faces.min() < 0 or faces.max() >= len(arrays["mesh_vertices"])):
            problems.append("mesh_faces index vertices that do not exist")
        problems += _coupling_problems(arrays["theta"], couplings)
    return problems


def _shape_text(shape) -> str:
    return "(" + ", ".join(str(s) for s in shape) + ("," if len(shape) == 1 else "") + ")"


def _coupling_problems(theta: np.ndarray, couplings) -> list[str]:
    problems = []
    for c in couplings:
        error = np.abs(theta[:, c["follower_index"]] - (c["multiplier"] * theta[:, c["source_index"]] + c["offset"]))
        if len(error) and error.max() > COUPLING_TOLERANCE:
            bad = int((error > COUPLING_TOLERANCE).sum())
            problems.append(f"coupling {c['follower']} <- {c['source']} violated in {bad} grasps "
                            f"(by up to {error.max():.3g} rad)")
    return problems


def read_experience(path: str | Path, dof: int | None = None, couplings=(), name: str | None = None,
                    points: int | None = None) -> GraspExperience:
    """One experience file as a GraspExperience; DatasetError naming the file when it is
    missing, truncated or inconsistent (shapes, NaN, dof, couplings, name)."""
    import torch

    from nicag.grasp import Grasp

    path = Path(path)
    arrays = _load_arrays(path)
    problems = check_experience_arrays(arrays, dof, couplings, points)
    if name is not None and "name" in arrays and str(arrays["name"]) != name:
        problems.append(f"holds object {str(arrays['name'])!r}, the manifest says {name!r}")
    if problems:
        raise DatasetError(f"{path}: " + "; ".join(problems))
    density = float(arrays["density"])
    vertices, faces = arrays["mesh_vertices"], arrays["mesh_faces"]
    return GraspExperience(
        name=str(arrays["name"]),
        points=arrays["points"],
        grasps=Grasp(*(torch.from_numpy(arrays[k]) for k in ("t", "q", "theta"))),
        split=arrays["split"],
        metrics={k[len(METRIC_PREFIX):]: v for k, v in arrays.items() if k.startswith(METRIC_PREFIX)},
        seed=int(arrays["seed"]),
        mesh_vertices=vertices if len(vertices) else None,
        mesh_faces=faces if len(faces) else None,
        density=density if np.isfinite(density) else None,
    )


# ---- the manifest ---------------------------------------------------------------------------
def hand_record(hand) -> dict:
    """The manifest's `hand` entry: name, dof, joint names and couplings."""
    spec = hand.spec
    return {
        "name": spec.name,
        "dof": spec.dof,
        "joint_names": list(spec.joint_names),
        "couplings": [{"follower": c.follower, "source": c.source, "multiplier": c.multiplier, "offset": c.offset}
                      for c in spec.couplings],
    }


def new_manifest(hand, created_by: str, recipe: Mapping[str, Any], sim: Mapping[str, Any], points: int) -> dict:
    """An empty manifest for a dataset of `hand` (no experiences yet, not complete)."""
    from nicag import __version__

    return {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "created_by": created_by,
        "nicag_version": __version__,
        "hand": hand_record(hand),
        "points": int(points),
        "recipe": dict(recipe),
        "sim": dict(sim),
        "experiences": [],
        "skipped": [],
        "order": [],
        "stream_seed": None,
        "complete": False,
        "updated": None,
    }


def write_manifest(directory: str | Path, manifest: dict) -> Path:
    """Write DIR/manifest.json atomically (the time of writing goes into `updated`)."""
    from nicag.io import write_text_atomic

    manifest["updated"] = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    path = Path(directory) / MANIFEST
    write_text_atomic(path, json.dumps(manifest, indent=1) + "\n")
    return path


def read_manifest(directory: str | Path) -> dict:
    """DIR/manifest.json, checked for its format name and version."""
    path = Path(directory) / MANIFEST
    if not Path(directory).is_dir():
        raise DatasetError(f"{directory}: no such dataset folder")
    if not path.is_file():
        raise DatasetError(f"{path}: missing; {directory} is not a nicag dataset (or it was never finished once)")
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT_NAME:
        raise DatasetError(f"{path}: not a {FORMAT_NAME} manifest")
    version = manifest.get("version")
    if not isinstance(version, int) or version > FORMAT_VERSION:
        raise DatasetError(f"{path}: format version {version!r}; this nicag reads up to {FORMAT_VERSION}")
    for key in ("hand", "experiences", "order"):
        if key not in manifest:
            raise DatasetError(f"{path}: the manifest has no {key!r}")
    return manifest


def _indexed_couplings(hand: Mapping[str, Any]) -> list[dict]:
    names = list(hand.get("joint_names", []))
    out = []
    for c in hand.get("couplings", []):
        if c["follower"] in names and c["source"] in names:
            out.append({**c, "follower_index": names.index(c["follower"]), "source_index": names.index(c["source"])})
    return out


# ---- the dataset ----------------------------------------------------------------------------
class GraspDataset:
    """A dataset folder, read lazily: the manifest now, each experience when asked for.

    `experience(name or index)` reads one file (checking its sha256 and arrays);
    `stream(seed=None)` is the GraspStream in the recorded order (or shuffled by seed).
    """

    def __init__(self, path: str | Path, verify: bool = True):
        self.path = Path(path)
        self.manifest = read_manifest(self.path)
        self.verify = verify
        self._entries = {e["name"]: e for e in self.manifest["experiences"]}
        self._couplings = _indexed_couplings(self.manifest["hand"])

    def __repr__(self) -> str:
        state = "complete" if self.complete else "incomplete"
        return f"GraspDataset({str(self.path)!r}, {len(self)} experiences, hand {self.hand_name!r}, {state})"

    @property
    def hand_name(self) -> str:
        """The hand the grasps are for."""
        return self.manifest["hand"]["name"]

    @property
    def dof(self) -> int:
        """Joint angles per grasp."""
        return int(self.manifest["hand"]["dof"])

    @property
    def joint_names(self) -> list[str]:
        """Joint names in theta order."""
        return list(self.manifest["hand"]["joint_names"])

    @property
    def names(self) -> list[str]:
        """Object names in the order they were made."""
        return list(self._entries)

    @property
    def order(self) -> list[str]:
        """Object names in stream order."""
        return list(self.manifest["order"])

    @property
    def complete(self) -> bool:
        """Whether the run that makes the dataset has finished."""
        return bool(self.manifest.get("complete"))

    @property
    def points(self) -> int:
        """Points per object cloud."""
        return int(self.manifest.get("points", 0))

    def __len__(self) -> int:
        return len(self._entries)

    def __contains__(self, name: object) -> bool:
        return name in self._entries

    def __iter__(self) -> Iterator[GraspExperience]:
        for name in self.order:
            yield self.experience(name)

    def entry(self, name: str) -> dict:
        """The manifest's record of one experience (file, sha256, counts, synthesis figures)."""
        if name not in self._entries:
            import difflib

            close = difflib.get_close_matches(name, self.names, n=3)
            hint = f"; did you mean {', '.join(close)}?" if close else ""
            raise DatasetError(f"{self.path}: no experience {name!r}{hint}")
        return self._entries[name]

    def file(self, name: str) -> Path:
        """The path of one experience file."""
        return self.path / self.entry(name)["file"]

    def experience(self, key: str | int) -> GraspExperience:
        """One experience, by object name or by position in stream order."""
        name = self.order[key] if isinstance(key, (int, np.integer)) and not isinstance(key, bool) else key
        entry = self.entry(name)
        path = self.path / entry["file"]
        if self.verify and path.is_file():
            verify(path, sha256_file(path), entry.get("sha256"), DatasetError, "the manifest's")
        return read_experience(path, self.dof, self._couplings, name, self.points or None)

    def stream(self, seed: int | None = None, points: int | None = None):
        """The GraspStream of the dataset: recorded order, or that order shuffled by `seed`;
        with `points`, every cloud thinned to that many of its points (GraspExperience.with_points)."""
        from nicag.data.stream import GraspStream

        return GraspStream([(name, _Loader(self, name, points)) for name in self.order], seed=seed)

    def sim_config(self):
        """The SimConfig the grasps were judged with (defaults when none is recorded)."""
        import dataclasses

        from nicag.data.synthesis import _sim_fields
        from nicag.sim import SimConfig

        known = {f.name for f in dataclasses.fields(SimConfig)}
        values = {k: v for k, v in _sim_fields(self.manifest.get("sim") or {}).items() if k in known}
        return SimConfig(**values)

    def success_test(self) -> dict | None:
        """The success test the grasps passed (`SimConfig.success_test()`), None if unrecorded
        (datasets made before it was recorded, or imported ones)."""
        return (self.manifest.get("recipe") or {}).get("success_test")

    def hand(self):
        """The Hand (loaded by its registered name)."""
        from nicag.hand import load_hand

        return load_hand(self.hand_name)

    def digest(self) -> str:
        """One sha256 of the dataset's contents (hand, points, stream order and each
        experience file's sha256): what a job that reads the dataset records of it."""
        from nicag.checksum import sha256_bytes

        content = {"hand": self.manifest["hand"], "points": self.points, "order": self.order,
                   "experiences": [[e["name"], e.get("sha256")] for e in self.manifest["experiences"]]}
        return sha256_bytes(json.dumps(content, sort_keys=True).encode())

    def summary(self) -> dict:
        """Counts for listings: experiences, grasps per split, skipped objects."""
        splits = {s: sum(e.get("splits", {}).get(s, 0) for e in self._entries.values()) for s in SPLITS}
        return {"experiences": len(self), "grasps": sum(e.get("grasps", 0) for e in self._entries.values()),
                "splits": splits, "skipped": len(self.manifest.get("skipped", [])), "complete": self.complete}


class _Loader:
    """A picklable `lambda: dataset.experience(name)`."""

    def __init__(self, dataset: GraspDataset, name: str, points: int | None = None):
        self.dataset, self.name, self.points = dataset, name, points

    def __call__(self) -> GraspExperience:
        experience = self.dataset.experience(self.name)
        return experience if self.points is None else experience.with_points(self.points)


def open_dataset(path: str | Path, verify: bool = True) -> GraspDataset:
    """The GraspDataset in folder `path` (its manifest is read now, experiences on demand)."""
    return GraspDataset(path, verify=verify)


def validate_dataset(path: str | Path) -> list[str]:
    """Every problem found in a dataset folder, each naming the file and what is wrong.

    Checked: the manifest (present, JSON, format, version, hand, at least one experience);
    per experience: the file exists, its sha256 matches, it reads as .npz, its arrays have
    the documented names, dtypes and shapes, at least one grasp, no NaN or inf, theta has the hand's dof, couplings hold, quaternions
    are unit, split labels are 0/1/2, and the stream order names exactly the experiences.
    An empty list means the dataset is sound.
    """
    path = Path(path)
    try:
        manifest = read_manifest(path)
    except DatasetError as exc:
        return [str(exc)]
    problems = []
    hand = manifest["hand"]
    dof = hand.get("dof")
    if not isinstance(dof, int) or dof < 1:
        problems.append(f"{path / MANIFEST}: hand dof {dof!r} is not a positive integer")
        dof = None
    elif len(hand.get("joint_names", [])) != dof:
        problems.append(f"{path / MANIFEST}: {len(hand.get('joint_names', []))} joint names for dof {dof}")
    couplings = _indexed_couplings(hand)
    if not manifest["experiences"]:
        state = "" if manifest.get("complete") else ", and its run has not finished (stopped early?)"
        skipped = len(manifest.get("skipped") or [])
        problems.append(f"{path / MANIFEST}: the dataset has no experiences"
                        f"{f' ({skipped} objects skipped)' if skipped else ''}{state}")
    names = []
    for entry in manifest["experiences"]:
        file = path / str(entry.get("file", ""))
        names.append(entry.get("name"))
        if not file.is_file():
            problems.append(f"{file}: missing (experience {entry.get('name')!r})")
            continue
        digest = sha256_file(file)
        if digest != entry.get("sha256"):
            problems.append(mismatch_message(file, digest, entry.get("sha256"), "the manifest's"))
        try:
            arrays = _load_arrays(file)
        except DatasetError as exc:
            problems.append(str(exc))
            continue
        found = check_experience_arrays(arrays, dof, couplings, manifest.get("points"))
        if "name" in arrays and str(arrays["name"]) != entry.get("name"):
            found.append(f"holds object {str(arrays['name'])!r}, the manifest says {entry.get('name')!r}")
        if "t" in arrays and len(arrays["t"]) != entry.get("grasps"):
            found.append(f"holds {len(arrays['t'])} grasps, the manifest says {entry.get('grasps')}")
        elif "t" in arrays and len(arrays["t"]) == 0:
            found.append("holds no grasps")
        problems += [f"{file}: {p}" for p in found]
    if sorted(map(str, manifest["order"])) != sorted(map(str, names)):
        problems.append(f"{path / MANIFEST}: the stream order does not list exactly the experiences")
    return problems
