"""Standard datasets: grasp streams that ship with nicag, each remade bit for bit by one call.

A stream large enough for the grasp model and the continual-learning comparison (300 grasps
an object) takes about 20 minutes of synthesis on two cores, more than a first bench on a
fresh machine should spend before it starts. The standard datasets ship the result in the
`nicag_datasets` package (the repository's `datasets/` folder), one folder each, with the
manifest that `nicag data make` wrote: the recipe, the success test and every experience
file's sha256. Synthesis is seeded object by object and runs on one thread per object, so
`remake_standard` gives the same files again (checked on this project's machine); another
CPU or other versions of torch, MuJoCo or numpy may change the last bits of some grasps,
and it then says which files differ.

    from nicag.data.standard import standard_path, remake_standard
    dataset = open_dataset(standard_path())            # the default, household-300-v1
    remake_standard("household-300-v1", "my_copy")     # [] when every file matches
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from nicag.errors import InputError


@dataclass(frozen=True)
class StandardDataset:
    """A shipped dataset: its folder in nicag_datasets and the `nicag data make` call that made it."""

    name: str
    folder: str
    hand: str
    objects: str
    preset: str
    grasps: int
    min_grasps: int
    seed: int
    about: str
    # fields of the preset's synthesis config as they were when the dataset was made,
    # where the defaults have changed since (`nicag data make --set FIELD=VALUE`)
    synthesis: tuple = ()

    def command(self, out: str = "DIR") -> str:
        """The `nicag data make` command line that makes this dataset in `out`."""
        changes = "".join(f" --set {field}={value:g}" if isinstance(value, float) else f" --set {field}={value}"
                          for field, value in self.synthesis)
        return (f"nicag data make --hand {self.hand} --objects {self.objects} --preset {self.preset} "
                f"--grasps {self.grasps} --min-grasps {self.min_grasps} --seed {self.seed}{changes} --out {out}")

    def synthesis_config(self):
        """The synthesis config its recipe runs with: the preset's, with `synthesis` changed."""
        from nicag.data.make import synthesis_config

        return synthesis_config(self.preset, "optimize", dict(self.synthesis))


STANDARD_DATASETS = {
    "household-300-v1": StandardDataset(
        name="household-300-v1", folder="household_300_v1", hand="dlr_hit2", objects="household", preset="quick",
        grasps=300, min_grasps=300, seed=0,
        about="the quick preset's household stream at 300 grasps an object (180 train / 60 val / 60 test): "
              "12 objects kept of 17 tried",
        synthesis=(("switch_contacts", 0.0),)),  # made before contact switching
}
DEFAULT_STANDARD = "household-300-v1"


def standard_dataset(name: str = DEFAULT_STANDARD) -> StandardDataset:
    """The StandardDataset registered as `name`; an InputError lists the names otherwise."""
    if name not in STANDARD_DATASETS:
        raise InputError(f"unknown standard dataset {name!r}; standard datasets: {', '.join(STANDARD_DATASETS)}")
    return STANDARD_DATASETS[name]


def standard_path(name: str = DEFAULT_STANDARD) -> Path:
    """The folder of the shipped dataset `name` (read it with nicag.data.open_dataset)."""
    from importlib.resources import files

    standard = standard_dataset(name)
    path = Path(str(files("nicag_datasets"))) / standard.folder
    if not (path / "manifest.json").is_file():
        raise InputError(f"standard dataset {name!r}: {path / 'manifest.json'} is missing from this installation")
    return path


def resolve_data(data: str | Path | None) -> Path:
    """A dataset folder given by path, by a standard dataset's name, or None for the default one."""
    if data is None:
        return standard_path(DEFAULT_STANDARD)
    if str(data) in STANDARD_DATASETS and not Path(data).exists():
        return standard_path(str(data))
    return Path(data)


def compare_with_standard(folder: str | Path, name: str = DEFAULT_STANDARD) -> list[str]:
    """What differs between the dataset in `folder` and the shipped `name`: the stream
    order, the objects kept and skipped, and each experience file's sha256 (as recorded in
    both manifests and as read from `folder`'s files). [] when they are the same, bit for bit."""
    from nicag.checksum import sha256_file
    from nicag.data.storage import read_manifest

    folder = Path(folder)
    shipped = read_manifest(standard_path(name))
    made = read_manifest(folder)  # a DatasetError names a missing folder or a bad manifest
    problems = []
    if made.get("order") != shipped.get("order"):
        problems.append(f"stream order differs: {made.get('order')} against the standard's {shipped.get('order')}")
    skipped = ({s["name"] for s in made.get("skipped", [])}, {s["name"] for s in shipped.get("skipped", [])})
    if skipped[0] != skipped[1]:
        problems.append(f"objects skipped differ: {sorted(skipped[0])} against the standard's {sorted(skipped[1])}")
    mine = {e["name"]: e for e in made.get("experiences", [])}
    for entry in shipped["experiences"]:
        other = mine.pop(entry["name"], None)
        if other is None:
            problems.append(f"{entry['name']}: missing")
            continue
        path = folder / other["file"]
        actual = sha256_file(path) if path.is_file() else None
        if actual != entry["sha256"]:
            problems.append(f"{entry['name']}: sha256 {actual or 'no file'} against the standard's {entry['sha256']}")
    problems += [f"{extra}: not in the standard dataset" for extra in mine]
    return problems


def remake_standard(name: str, out: str | Path, workers: int | None = None, progress: bool = True) -> list[str]:
    """Make the standard dataset `name` again in `out` from its recipe (`nicag data make`
    with the recorded options; resumable like any dataset) and compare it with the shipped
    one: the list of differences, [] when every file is the same, bit for bit."""
    from nicag.data.make import make_dataset

    standard = standard_dataset(name)
    make_dataset(out, standard.hand, standard.objects, preset=standard.preset, grasps=standard.grasps,
                 min_grasps=standard.min_grasps, seed=standard.seed, workers=workers, progress=progress,
                 synthesis=standard.synthesis_config())
    return compare_with_standard(out, name)
