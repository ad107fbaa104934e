"""A finished (or running) `nicag run` from Python: its hand, its model, grasps for any
mesh and their verdicts."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from nicag.errors import InputError
from nicag.grasp import Grasp


class Run:
    """A run folder. `hand` and `model` are its hand and its latest model (the final one
    when the run is finished, else the last checkpoint's); `summary` its numbers (None
    while it runs)."""

    def __init__(self, folder: str | Path, hand=None):
        from nicag.jobs import read_job

        self.folder = Path(folder)
        job = read_job(self.folder) if self.folder.is_dir() else None
        if job is None or job.get("command") != "nicag run":
            raise InputError(f"{self.folder}: not a nicag run folder (no job.json of `nicag run`)")
        self.config = json.loads((self.folder / "config.json").read_text())
        self._hand = None if hand is None else self._checked_hand(hand, "the hand given")
        self._model = None

    def __repr__(self) -> str:
        return f"Run({str(self.folder)!r}, hand={self.config['hand']['name']!r}, strategy={self.config['strategy']!r})"

    @property
    def finished(self) -> bool:
        return (self.folder / "summary.json").is_file() and (self.folder / "model.pt").is_file()

    @property
    def summary(self) -> dict | None:
        path = self.folder / "summary.json"
        return json.loads(path.read_text()) if path.is_file() else None

    @property
    def hand(self):
        if self._hand is None:
            record = self.config["hand"]
            urdf = record.get("urdf")
            if urdf is None:
                from nicag.errors import UnknownPluginError

                try:
                    self._hand = self._checked_hand(record["name"], f"registered hand {record['name']!r}")
                except UnknownPluginError:
                    raise InputError(f"{self.folder}: the run's hand {record['name']!r} is not a registered hand and "
                                     f"the run did not record its URDF file; give the hand: "
                                     f"load_run(folder, hand=URDF_OR_SPEC)") from None
            elif not Path(urdf).is_file():
                raise InputError(f"{self.folder}: the run's hand {record['name']!r} was read from {urdf}, which is "
                                 f"not there any more; give the hand: load_run(folder, hand=URDF_OR_SPEC)")
            else:
                self._hand = self._checked_hand(urdf, urdf)
        return self._hand

    def _checked_hand(self, hand, what: str):
        """The Hand of `hand` (a name, URDF path, HandSpec or Hand), refused unless it is the
        run's: the same name, joints and couplings as the run recorded."""
        from nicag.data.storage import hand_record
        from nicag.hand import load_hand

        loaded = load_hand(hand)
        recorded = {k: v for k, v in self.config["hand"].items() if k != "urdf"}
        if hand_record(loaded) != recorded:
            raise InputError(f"{self.folder}: {what} is not the run's hand: it is {loaded.spec.name!r} with "
                             f"{loaded.spec.dof} joints, the run's is {recorded['name']!r} with {recorded['dof']} "
                             f"(name, joint names and couplings must all match)")
        return loaded

    @property
    def model(self):
        if self._model is None:
            self._model = self._load_model()
        return self._model

    def _load_model(self):
        if self.finished:
            from nicag.model import load_checkpoint

            return load_checkpoint(self.folder / "model.pt", hand=self.hand)
        from nicag.model import GraspCVAE
        from nicag.run.loop import CHECKPOINT_FORMAT, CHECKPOINTS
        from nicag.sealed import load_sealed

        files = sorted((self.folder / CHECKPOINTS).glob("experience_*.pt"))
        if not files:
            raise InputError(f"{self.folder}: the run has no trained model yet")
        from nicag.model import make_model_config

        preset = self.config["preset"]
        model = GraspCVAE(self.hand, make_model_config(preset["model"], num_points=preset["points"]))
        model.load_state_dict(load_sealed(files[-1], CHECKPOINT_FORMAT, "run checkpoint")["model"])
        return model

    def generate(self, mesh_or_cloud, n: int = 20, seed: int = 0, refine: bool | int = False,
                 candidates: int | None = None):
        """n grasps (nicag.Grasp) for a mesh (trimesh.Trimesh, GraspObject, mesh file or
        object name), in that mesh's own frame; or for a point cloud ((N, 3) points on an
        object's surface, in metres), in the cloud's frame. refine: refine them on the mesh
        instead (nicag.refine; True: the number of steps the run chose on its seen objects,
        else its preset's; an int: that many):
        `candidates` times n grasps are generated and refined and the n of lowest grasp
        energy returned (default the run's refine_candidates, else REFINE_CANDIDATES; 1:
        the n generated grasps refined)."""
        if not refine:
            return self._generate(mesh_or_cloud, n, seed)
        if isinstance(mesh_or_cloud, (np.ndarray, torch.Tensor)):
            raise InputError("refinement needs the object's mesh, not only a point cloud")
        from nicag.objects import as_object, grasp_frame_origin
        from nicag.refine import REFINE_CANDIDATES, REFINE_STEPS, refine_drawn

        preset = self.config["preset"]
        chosen = (self.summary or {}).get("refine_steps")
        steps = (chosen or preset.get("refine_steps") or REFINE_STEPS) if refine is True else int(refine)
        if candidates is None:
            candidates = preset.get("refine_candidates") or REFINE_CANDIDATES

        def draw(m):
            return self._generate(mesh_or_cloud, m, seed)

        if isinstance(mesh_or_cloud, (str, Path)):  # refined in the centred object's frame, then moved back
            obj = self._named_object(mesh_or_cloud)
            shift = grasp_frame_origin(mesh_or_cloud, obj)

            def centred(m):
                grasps = draw(m)
                return Grasp(grasps.t - grasps.t.new_tensor(shift), grasps.q, grasps.theta)

            moved = refine_drawn(self.hand, obj, centred, n, candidates=candidates, steps=steps, seed=seed)
            return Grasp(moved.t + moved.t.new_tensor(shift), moved.q, moved.theta)
        return refine_drawn(self.hand, as_object(mesh_or_cloud), draw, n, candidates=candidates, steps=steps, seed=seed)

    def _generate(self, mesh_or_cloud, n: int, seed: int):
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise InputError(f"n must be a positive integer, got {n!r}")
        if isinstance(mesh_or_cloud, (np.ndarray, torch.Tensor)):
            points = np.asarray(mesh_or_cloud.detach().cpu() if isinstance(mesh_or_cloud, torch.Tensor)
                                else mesh_or_cloud, dtype=np.float64)
            if points.ndim != 2 or points.shape[1] != 3 or len(points) < 16:
                raise InputError(f"a point cloud must be (N, 3) with N >= 16, got shape {points.shape}")
            if not np.isfinite(points).all():
                raise InputError(f"the point cloud has {int((~np.isfinite(points)).any(axis=1).sum())} points "
                                 "with NaN or infinite coordinates")
            # the model's frame is centred on the object; the cloud's mean stands for its centre
            centre = points.mean(axis=0)
            k = self.model.config.num_points
            rng = np.random.default_rng(seed)
            chosen = points[rng.choice(len(points), k, replace=len(points) < k)] - centre
            self.model.eval()
            grasps = self.model.generate(torch.tensor(chosen, dtype=torch.float32), n,
                                         generator=torch.Generator().manual_seed(seed))
            return Grasp(grasps.t + torch.tensor(centre, dtype=grasps.t.dtype), grasps.q, grasps.theta)
        from nicag.model.generate import generate_grasps

        if isinstance(mesh_or_cloud, (str, Path)):
            # a name of the run's unseen objects: the shape it judged (a mesh file keeps its path,
            # and with it its own frame)
            judged = self._judged_object(mesh_or_cloud)
            mesh_or_cloud = mesh_or_cloud if judged is None else judged
        return generate_grasps(self.model, mesh_or_cloud, n=n, seed=seed)

    def _judged_object(self, name):
        """The GraspObject the run judged as its unseen object `name`, or None for any other
        name or file: an adversarial name is made with the run's UNSEEN_SEED, not seed 0,
        whose object of the same name is another shape."""
        from nicag.objects import load_object
        from nicag.run.inputs import UNSEEN_SEED

        name = str(name)
        if name in self.config.get("unseen", []) and name.startswith("adversarial/"):
            return load_object(name, seed=UNSEEN_SEED)
        return None

    def _named_object(self, mesh):
        """The GraspObject of a mesh file or object name, the run's unseen ones as it judged them."""
        from nicag.objects import load_object

        judged = self._judged_object(mesh)
        return load_object(str(mesh)) if judged is None else judged

    def evaluate(self, mesh, grasps):
        """The headline success test and the penetration metrics of `grasps` on `mesh`
        (grasps in the mesh's own frame): a nicag.evaluate.GraspQuality."""
        from nicag.evaluate import evaluate_grasps
        from nicag.objects import as_object, grasp_frame_origin

        if not isinstance(grasps, Grasp):
            raise InputError(f"grasps must be a nicag.Grasp, got {type(grasps).__name__}")
        if grasps.dof != self.hand.spec.dof:
            raise InputError(f"grasps have {grasps.dof} joint angles; hand {self.hand.spec.name!r} has "
                             f"{self.hand.spec.dof}")
        if isinstance(mesh, (str, Path)):
            obj = self._named_object(mesh)
            offset = grasp_frame_origin(mesh, obj)
            grasps = Grasp(grasps.t - torch.tensor(offset, dtype=grasps.t.dtype), grasps.q, grasps.theta)
        else:
            obj = as_object(mesh)
        return evaluate_grasps(self.hand, obj, grasps)


def load_run(folder: str | Path, hand=None) -> Run:
    """The `nicag run` in `folder` (finished or running). hand: the run's hand (a name, URDF
    path, HandSpec or Hand), checked against the run's record; by default the registered
    hand of the run's name, or the URDF file the run read it from."""
    return Run(folder, hand=hand)
