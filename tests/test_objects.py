"""Objects: procedural sets, folders of meshes, watertight repair, convex parts and the CLI."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from nicag.errors import InputError, NicagError, ObjectError, UnknownPluginError
from nicag.objects import (
    DEFAULT_DENSITY,
    GraspObject,
    ObjectSet,
    as_object,
    convex_parts,
    load_object,
    load_object_set,
    make_watertight,
    object_set_names,
)
from nicag.objects.size import ObjectSizeError, size_problem

# CoACD settings small enough for a test (about a second for a mug)
FAST_COACD = dict(resolution=300, mcts_iterations=20, threshold=0.08, max_parts=-1)


@pytest.fixture(scope="module")
def household_set():
    return load_object_set("household")


@pytest.fixture(scope="module")
def adversarial_set():
    return load_object_set("adversarial")


def _centred(obj: GraspObject) -> bool:
    return np.abs(obj.mesh.center_mass).max() < 1e-9


# ---------------------------------------------------------------- procedural sets


def test_builtin_object_sets_are_registered():
    assert {"household", "adversarial", "folder"} <= set(object_set_names())


def test_household_objects_are_watertight_sized_and_centred(household_set):
    assert len(household_set) == 36  # four of each kind
    kinds = set()
    for obj in household_set:
        assert re.fullmatch(r"household/[a-z]+_\d\d", obj.name)
        kinds.add(obj.params["kind"])
        assert obj.mesh.is_watertight and obj.mesh.is_winding_consistent, obj.name
        assert obj.volume > 0, obj.name
        assert 0.04 <= obj.extents.min() and obj.extents.max() <= 0.25, (obj.name, obj.extents)
        assert _centred(obj), obj.name
        assert obj.mass == pytest.approx(obj.volume * DEFAULT_DENSITY)
    assert kinds == {"box", "cylinder", "sphere", "ellipsoid", "capsule", "cone", "bottle", "mug", "bowl"}


def test_household_is_reproducible_per_seed_and_stable_as_it_grows(household_set):
    again = load_object_set("household", seed=0)
    other = load_object_set("household", seed=1)
    longer = load_object_set("household", n=40)
    assert longer.names()[:36] == household_set.names()
    for k, obj in enumerate(household_set):
        assert np.array_equal(obj.mesh.vertices, again[k].mesh.vertices), obj.name
        assert np.array_equal(obj.mesh.vertices, longer[k].mesh.vertices), obj.name
        assert not np.allclose(obj.extents, other[k].extents), obj.name


def test_mugs_are_hollow_with_a_handle(household_set):
    mug = household_set["mug_00"]
    assert mug is household_set["household/mug_00"]
    # the cavity and the handle's hole leave far less than the hull's volume
    assert mug.volume < 0.6 * mug.mesh.convex_hull.volume
    assert mug.mesh.euler_number == 0  # one hole through it: a genus-1 surface


def test_adversarial_grid_is_watertight_sized_and_graded(adversarial_set):
    assert len(adversarial_set) == 25
    fill = np.zeros((5, 5))
    for obj in adversarial_set:
        c, d = obj.params["complexity"], obj.params["difficulty"]
        assert obj.name == f"adversarial/c{c}_d{d}"
        assert obj.mesh.is_watertight and obj.volume > 0, obj.name
        assert 0.05 - 1e-9 <= obj.extents.max() <= 0.15 + 1e-9, (obj.name, obj.extents)
        assert _centred(obj), obj.name
        fill[c, d] = obj.volume / obj.mesh.convex_hull.volume
    # more complex shapes are less convex, on average over the difficulty grades
    means = fill.mean(axis=1)
    assert means[0] > means[2] > means[4]


def test_adversarial_is_reproducible_per_seed(adversarial_set):
    again = load_object_set("adversarial", n=25, seed=0)
    other = load_object_set("adversarial", seed=7)
    for k in (0, 12, 24):
        assert np.array_equal(adversarial_set[k].mesh.vertices, again[k].mesh.vertices)
        assert not np.allclose(adversarial_set[k].mesh.vertices, other[k].mesh.vertices)
    more = load_object_set("adversarial", n=27, complexity_levels=5, difficulty_levels=5)
    assert more.names()[25:] == ["adversarial/c0_d0_v1", "adversarial/c0_d1_v1"]


def test_object_set_indexing_and_errors(household_set):
    assert isinstance(household_set, ObjectSet)
    assert household_set[-1].name == household_set.names()[-1]
    assert "mug_01" in household_set and "teapot_00" not in household_set
    with pytest.raises(ObjectError, match="mug_0"):
        household_set["mugg_01"]
    with pytest.raises(IndexError):
        household_set[36]


def test_one_household_set_for_the_data_presets_and_every_command():
    from nicag.data.make import PRESETS
    from nicag.objects.household import household_size_for

    quick = load_object_set("household", n=PRESETS["quick"].set_size)
    # the quick stream is drawn from these names, and the default set lists the same ones
    assert load_object_set("household").names() == quick.names()
    assert "household/mug_03" in quick.names()
    for k, name in enumerate(quick.names()):
        assert household_size_for(name) == k + 1
    # a name of a larger set (the paper preset's 400) resolves without saying its size
    last = load_object_set("household", n=PRESETS["paper"].set_size)
    name = last.names()[-1]
    assert name not in quick and load_object(name).name == name
    assert np.array_equal(load_object(name).mesh.vertices, last[-1].mesh.vertices)
    for bad in ("household/mug_3", "household/mug_003", "household/teapot_00", "household/mug"):
        assert household_size_for(bad) is None
    with pytest.raises(ObjectError, match="did you mean household/mug_03"):
        load_object("household/mug_3")
    # a set of an explicit size still holds only its own objects
    with pytest.raises(ObjectError, match="no object 'household/mug_03'"):
        load_object("household/mug_03", n=27)


def test_adversarial_variants_resolve_by_name():
    from nicag.objects.adversarial import adversarial_size_for

    more = load_object_set("adversarial", n=36)
    for k, name in enumerate(more.names()):
        assert adversarial_size_for(name) == k + 1
    assert np.array_equal(load_object("adversarial/c2_d0_v1").mesh.vertices, more["c2_d0_v1"].mesh.vertices)
    assert adversarial_size_for("adversarial/c1_d2", complexity_levels=2, difficulty_levels=3) == 6
    for bad in ("adversarial/c5_d0", "adversarial/c0_d0_v0", "adversarial/c01_d0"):
        assert adversarial_size_for(bad) is None


def test_unknown_object_set_lists_the_available_ones():
    with pytest.raises(UnknownPluginError) as info:
        load_object_set("househld")
    message = str(info.value)
    assert "household" in message and "adversarial" in message and "folder" in message


def test_bad_set_parameters_are_input_errors():
    with pytest.raises(InputError, match="household"):
        load_object_set("household", colour="red")
    with pytest.raises(InputError, match="n must"):
        load_object_set("adversarial", n=0)


# ---------------------------------------------------------------- GraspObject, repair


def test_as_object_accepts_meshes_and_objects():
    mesh = trimesh.creation.box((0.05, 0.06, 0.07))
    mesh.apply_translation((0.1, 0.0, 0.0))
    kept = as_object(mesh, name="brick")
    assert kept.name == "brick" and np.allclose(kept.mesh.vertices, mesh.vertices)
    centred = as_object(mesh, name="brick", center=True)
    assert _centred(centred) and np.allclose(centred.origin, (0.1, 0, 0))
    assert np.allclose(centred.mesh.vertices + centred.origin, mesh.vertices)
    assert as_object(centred) is centred
    assert np.allclose(centred.extents, (0.05, 0.06, 0.07))
    assert as_object(centred, density=1000).mass == pytest.approx(2 * centred.mass)
    with pytest.raises(InputError):
        as_object("box.stl")


def test_small_hole_is_repaired():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    holed = trimesh.Trimesh(box.vertices, box.faces[1:], process=False)
    assert not holed.is_watertight
    repaired = make_watertight(holed, "holed_box")
    assert repaired.is_watertight and repaired.volume == pytest.approx(box.volume)


def test_seams_and_inverted_faces_are_repaired():
    sphere = trimesh.creation.icosphere(2, radius=0.03)
    split = trimesh.Trimesh(sphere.vertices[sphere.faces].reshape(-1, 3),
                            np.arange(3 * len(sphere.faces)).reshape(-1, 3)[:, ::-1], process=False)
    repaired = make_watertight(split, "seamed")
    assert repaired.is_watertight and repaired.volume == pytest.approx(sphere.volume)


def test_a_dangling_triangle_on_an_edge_is_removed():
    # a 5 cm cube with one triangle hanging off an edge, as scans carry them: that edge is
    # then shared by three faces and the fin's other two edges are open
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    a, b = box.edges_unique[0]
    tip = len(box.vertices)
    vertices = np.vstack([box.vertices, 2 * box.vertices[[a, b]].mean(0)])  # outward, off the edge's line
    finned = trimesh.Trimesh(vertices, np.vstack([box.faces, [[a, b, tip]]]), process=False)
    assert not finned.is_watertight
    repaired = make_watertight(finned, "finned_box")
    assert repaired.is_watertight and len(repaired.faces) == 12
    assert repaired.volume == pytest.approx(0.05 ** 3) and "removed 1 dangling face" in repaired.metadata["repairs"]


def test_large_hole_is_refused_with_the_name():
    can = trimesh.creation.cylinder(0.03, 0.1, sections=32)
    open_can = trimesh.Trimesh(can.vertices, can.faces[can.face_normals[:, 2] < 0.99], process=False)
    with pytest.raises(ObjectError, match="open_can.*not watertight"):
        make_watertight(open_can, "open_can")
    with pytest.raises(InputError, match="open_can"):
        GraspObject("open_can", open_can)


def test_nan_vertices_are_refused():
    box = trimesh.creation.box((0.05, 0.05, 0.05))
    vertices = box.vertices.copy()
    vertices[3] = np.nan
    with pytest.raises(InputError, match="nan_box.*NaN"):
        as_object(trimesh.Trimesh(vertices, box.faces, process=False), name="nan_box")


# ---------------------------------------------------------------- folder set


def _box(x, y, z):
    return trimesh.creation.box((x, y, z))


@pytest.fixture
def mesh_folder(tmp_path):
    root = tmp_path / "meshes"
    root.mkdir()
    _box(0.05, 0.06, 0.08).export(root / "brick.obj")
    can = trimesh.creation.cylinder(30.0, 100.0, sections=32)  # millimetres
    can.export(root / "can_mm.stl")
    (root / "egad").mkdir()
    trimesh.creation.icosphere(2, radius=40.0).export(root / "egad" / "A0.obj")
    # the published YCB layout: one folder per object, meshes of several qualities
    cracker = root / "003_cracker_box"
    (cracker / "google_16k").mkdir(parents=True)
    (cracker / "poisson").mkdir()
    _box(0.06, 0.16, 0.21).export(cracker / "google_16k" / "textured.obj")
    _box(0.06, 0.16, 0.22).export(cracker / "poisson" / "textured.ply")
    (cracker / "google_16k" / "texture_map.png").write_bytes(b"not a mesh")
    sugar = root / "004_sugar_box" / "poisson"
    sugar.mkdir(parents=True)
    _box(0.04, 0.09, 0.175).export(sugar / "textured.ply")
    return root


def test_folder_reads_files_and_the_ycb_layout(mesh_folder):
    objects = load_object_set("folder", path=mesh_folder)
    assert objects.name == "meshes"
    assert objects.names() == [
        "meshes/003_cracker_box", "meshes/004_sugar_box", "meshes/brick", "meshes/can_mm", "meshes/egad/A0",
    ]
    cracker = objects["003_cracker_box"]
    assert cracker.source.endswith(os.path.join("google_16k", "textured.obj"))  # the best of the two
    assert np.allclose(sorted(cracker.extents), (0.06, 0.16, 0.21))
    assert np.allclose(sorted(objects["004_sugar_box"].extents), (0.04, 0.09, 0.175))
    for name in objects.names():
        if "can_mm" not in name and "egad" not in name:  # those files are in millimetres
            obj = objects[name]
            assert obj.mesh.is_watertight and _centred(obj), obj.name
    # one object by file, by name in a folder, or by set and name
    assert load_object(str(mesh_folder / "brick.obj")).name == "brick"
    assert load_object("003_cracker_box", path=mesh_folder).name == "meshes/003_cracker_box"
    assert load_object("household/cone_01").params["kind"] == "cone"
    with pytest.raises(ObjectError, match="object sets: .*household"):
        load_object("teapot")


def test_folder_rescaling_rules(mesh_folder):
    metres = load_object_set("folder", path=mesh_folder)  # the default: file units are metres, nothing guessed
    assert metres["brick"].scale == 1.0 and metres["brick"].extents.max() == pytest.approx(0.08)
    with pytest.raises(ObjectSizeError, match=r"meshes/can_mm \(.*can_mm\.stl\): 10000 cm across"):
        metres["can_mm"]
    can = load_object_set("folder", path=mesh_folder, units="mm")["can_mm"]
    assert can.scale == 0.001 and can.extents.max() == pytest.approx(0.1)
    assert load_object_set("folder", path=mesh_folder, scale=0.001)["can_mm"].extents.max() == pytest.approx(0.1)
    fixed = load_object_set("folder", path=mesh_folder, scale=0.5)
    assert fixed["brick"].extents.max() == pytest.approx(0.04)
    fit = load_object_set("folder", path=mesh_folder, scale="fit", size=0.12, pattern="egad/*.obj")
    assert fit.names() == ["meshes/egad/A0"]
    assert fit[0].extents.max() == pytest.approx(0.12)
    for bad, message in (("huge", "scale must be"), ("auto", "scale must be"), (-1.0, "positive number")):
        with pytest.raises(InputError, match=message):
            load_object_set("folder", path=mesh_folder, scale=bad)
    with pytest.raises(InputError, match="scale 0.01 and units 'mm' .* disagree"):
        load_object_set("folder", path=mesh_folder, scale=0.01, units="mm")
    with pytest.raises(InputError, match="units must be one of m, cm, mm"):
        load_object_set("folder", path=mesh_folder, units="inch")


# ---------------------------------------------------------------- size check
def test_objects_of_implausible_size_are_refused_by_name(tmp_path):
    _box(0.005, 0.004, 0.003).export(tmp_path / "bead.stl")  # 5 mm, 0.03 g: written in metres, or a bead
    _box(2.0, 1.0, 0.5).export(tmp_path / "crate.stl")  # 2 m
    _box(60.0, 50.0, 80.0).export(tmp_path / "brick_mm.obj")  # 8 cm, written in millimetres
    with pytest.raises(ObjectSizeError) as bead:
        load_object(str(tmp_path / "bead.stl"))
    # 0.5 cm across; 5 x 4 x 3 mm at 500 kg/m^3 = 0.03 g; nothing in m, cm or mm fits, so the
    # scale that makes it 10 cm across: 0.1 / 0.005 = 20
    assert str(bead.value) == (
        f"bead ({tmp_path / 'bead.stl'}): 0.5 cm across and 0.03 g at 1 m per mesh unit, smaller than 1 cm and "
        "lighter than 1 g for a grasp object (1 to 40 cm, at least 1 g); give --scale 20 to read it at a "
        "plausible size")
    with pytest.raises(ObjectSizeError) as crate:
        load_object(str(tmp_path / "crate.stl"))
    # 200 cm across and 1 m^3 * 500 kg/m^3 = 500000 g; read as centimetres it is 2 cm and 0.5 g (too
    # light), as millimetres 2 mm: no unit fits, so 0.1 / 2 = 0.05
    assert f"crate ({tmp_path / 'crate.stl'}): 200 cm across and 500000 g at 1 m per mesh unit, larger than 40 cm" \
        in str(crate.value) and str(crate.value).endswith("give --scale 0.05 to read it at a plausible size")
    with pytest.raises(ObjectSizeError, match=r"brick_mm .*: 8000 cm across .* give --scale 0.001 \(--units mm\)"):
        load_object(str(tmp_path / "brick_mm.obj"))
    brick = load_object(str(tmp_path / "brick_mm.obj"), units="mm")
    np.testing.assert_allclose(sorted(brick.extents), (0.05, 0.06, 0.08))
    assert brick.mass == pytest.approx(0.05 * 0.06 * 0.08 * 500)  # 120 g
    assert issubclass(ObjectSizeError, ObjectError)
    # a folder survey names every refused file before any object is made
    from nicag.objects.folder import check_folder_sizes

    with pytest.raises(ObjectSizeError, match=r"3 of 3 meshes under .* not a plausible size: .*bead .*brick_mm .*crate"):
        check_folder_sizes(tmp_path)
    check_folder_sizes(tmp_path, units="mm", pattern="brick_mm.obj")


def test_built_in_objects_are_a_plausible_size(household_set, adversarial_set):
    for obj in [*household_set, *adversarial_set]:
        assert size_problem(float(obj.extents.max()), obj.mass) is None, obj.name


def test_folder_repairs_or_refuses_open_meshes(tmp_path):
    box = _box(0.05, 0.05, 0.05)
    trimesh.Trimesh(box.vertices, box.faces[1:], process=False).export(tmp_path / "chipped.stl")
    can = trimesh.creation.cylinder(0.03, 0.1, sections=32)
    trimesh.Trimesh(can.vertices, can.faces[can.face_normals[:, 2] < 0.99], process=False).export(tmp_path / "open.stl")
    objects = load_object_set("folder", path=tmp_path)
    assert objects["chipped"].mesh.is_watertight
    with pytest.raises(ObjectError, match=r"open\.stl"):
        objects["open"]
    with pytest.raises(ObjectError, match="not a directory"):
        load_object_set("folder", path=tmp_path / "missing")


# ---------------------------------------------------------------- convex parts and cache


def test_convex_box_is_one_part_without_decomposing(tmp_path):
    box = as_object(_box(0.05, 0.06, 0.07), name="box")
    parts = box.convex_parts(cache_dir=tmp_path)
    assert len(parts) == 1 and parts[0].volume == pytest.approx(box.volume)
    assert list(tmp_path.iterdir()) == []  # CoACD never ran, nothing was cached


@pytest.fixture(scope="module")
def mug_parts(tmp_path_factory, household_set):
    cache = tmp_path_factory.mktemp("convex")
    mug = household_set["mug_00"]
    return mug, cache, convex_parts(mug, cache_dir=cache, **FAST_COACD)


def test_mug_decomposes_into_parts_that_cover_it(mug_parts):
    mug, _, parts = mug_parts
    assert len(parts) > 2
    assert all(part.is_convex and part.is_watertight for part in parts)
    union = trimesh.boolean.union(parts, engine="manifold")
    assert 0.95 * mug.volume < union.volume < 1.5 * mug.volume
    assert union.volume < 0.7 * mug.mesh.convex_hull.volume


def test_second_call_reads_the_cache(mug_parts):
    mug, cache, parts = mug_parts
    (cached,) = cache.glob("*.npz")
    stamp = cached.stat().st_mtime_ns
    again = convex_parts(mug.mesh, cache_dir=cache, **FAST_COACD)
    assert cached.stat().st_mtime_ns == stamp
    assert len(again) == len(parts)
    assert all(np.allclose(a.vertices, b.vertices) for a, b in zip(again, parts))
    other = convex_parts(mug.mesh, cache_dir=cache, **{**FAST_COACD, "max_parts": 4})
    assert len(other) <= 4 and len(list(cache.glob("*.npz"))) == 2  # other options, other key


def test_corrupt_cache_is_recomputed(mug_parts, tmp_path):
    mug, cache, parts = mug_parts
    for cached in cache.glob("*.npz"):  # same keys, garbage contents
        (tmp_path / cached.name).write_bytes(b"PK\x03\x04 truncated")
    again = convex_parts(mug.mesh, cache_dir=tmp_path, **FAST_COACD)
    assert len(again) == len(parts)
    readable = []
    for cached in tmp_path.glob("*.npz"):
        try:
            with np.load(cached) as data:
                readable.append(int(data["count"]))
        except Exception:
            pass
    assert readable == [len(parts)]  # the one asked for was rewritten


def test_environment_chooses_the_default_cache(monkeypatch, tmp_path):
    from nicag.objects import default_cache_dir

    monkeypatch.setenv("NICAG_CACHE", str(tmp_path))
    assert default_cache_dir() == tmp_path / "convex"


# ---------------------------------------------------------------- CLI


def _cli(*args, cwd):
    env = {**os.environ, "NICAG_CACHE": str(cwd)}
    return subprocess.run([sys.executable, "-m", "nicag.cli.main", "objects", *args],
                          capture_output=True, text=True, cwd=cwd, env=env, timeout=120)


def test_cli_list_and_show(tmp_path, mesh_folder):
    sets = _cli("list", cwd=tmp_path)
    assert sets.returncode == 0, sets.stderr
    assert "household" in sets.stdout and "adversarial" in sets.stdout
    listing = _cli("list", "household", "-n", "3", cwd=tmp_path)
    assert listing.returncode == 0, listing.stderr
    assert "household/sphere_00" in listing.stdout and "yes" in listing.stdout
    folder = _cli("list", "--path", str(mesh_folder), cwd=tmp_path)
    assert folder.returncode == 0 and "meshes/003_cracker_box" in folder.stdout
    quick = _cli("list", "household", cwd=tmp_path)  # the quick data preset's set
    assert quick.returncode == 0, quick.stderr
    listed = re.findall(r"^(household/\S+)", quick.stdout, flags=re.M)
    assert listed == load_object_set("household").names() and "household/mug_03" in listed
    png = tmp_path / "mug.png"
    shown = _cli("show", "household/mug_03", "--render", str(png), cwd=tmp_path)
    assert shown.returncode == 0, shown.stderr
    assert "mass" in shown.stdout and "watertight yes" in shown.stdout
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_cli_bad_name_exits_1_without_traceback(tmp_path):
    for args in (("show", "household/teapot_00"), ("list", "kitchen"), ("show", "nowhere")):
        result = _cli(*args, cwd=tmp_path)
        assert result.returncode == 1, args
        assert "Traceback" not in result.stderr and result.stderr.startswith("nicag: error:"), result.stderr


def test_errors_are_nicag_errors():
    assert issubclass(ObjectError, NicagError) and issubclass(ObjectError, ValueError)


def test_cli_reads_mesh_units_and_refuses_implausible_sizes(tmp_path):
    _box(60.0, 50.0, 80.0).export(tmp_path / "brick_mm.stl")
    refused = _cli("show", str(tmp_path / "brick_mm.stl"), cwd=tmp_path)
    assert refused.returncode == 1 and "Traceback" not in refused.stderr
    assert refused.stderr.count("\n") == 1 and "brick_mm" in refused.stderr and "8000 cm across" in refused.stderr
    assert "give --scale 0.001 (--units mm)" in refused.stderr
    for option in (("--units", "mm"), ("--scale", "0.001")):
        shown = _cli("show", str(tmp_path / "brick_mm.stl"), *option, cwd=tmp_path)
        assert shown.returncode == 0, shown.stderr
        assert "extents         6.0 x 5.0 x 8.0 cm" in shown.stdout and "mass            120.0 g" in shown.stdout
    listed = _cli("list", "--path", str(tmp_path), "--units", "mm", cwd=tmp_path)
    assert listed.returncode == 0 and "120.0" in listed.stdout, listed.stderr
    for args, message in ((("show", "household/mug_03", "--units", "mm"), "give --path DIR or a mesh file"),
                          (("show", str(tmp_path / "brick_mm.stl"), "--scale", "big"), "--scale must be a positive"),
                          (("show", str(tmp_path / "brick_mm.stl"), "--scale", "0.01", "--units", "mm"), "disagree")):
        result = _cli(*args, cwd=tmp_path)
        assert result.returncode == 1 and message in result.stderr and "Traceback" not in result.stderr, result.stderr
