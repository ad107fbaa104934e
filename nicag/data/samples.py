"""(point cloud, grasp) pairs, the unit every layer trades in: experiences and the stream
make them, augmentation turns them, training and evaluation consume them.

It lives in the data layer so that the data layer never imports the training layer;
the training module imports it from here and still offers it under its old name, for
compatibility. Import it as `nicag.data.SampleSet` or from `nicag.data.samples`.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from nicag.errors import InputError
from nicag.grasp import Grasp


@dataclass
class SampleSet:
    """(point cloud, grasp) pairs: one cloud per object, and each grasp's object index."""

    points: torch.Tensor  # (O, N, 3)
    object_index: torch.Tensor  # (M,) long
    grasps: Grasp  # (M,)
    # the objects' signed distance fields (nicag.energy.object_field.FieldStack), one per
    # cloud, for the training terms that need to know what is inside an object; None when
    # the samples came without their meshes
    fields: object = None

    def __post_init__(self):
        if self.points.ndim != 3 or self.points.shape[-1] != 3:
            raise InputError(f"SampleSet points must be (objects, N, 3), got {tuple(self.points.shape)}")
        if self.object_index.shape != self.grasps.batch_shape:
            raise InputError("SampleSet needs one object index per grasp")
        if len(self.object_index) and int(self.object_index.max()) >= len(self.points):
            raise InputError("SampleSet object index out of range")
        if self.fields is not None and len(self.fields) != len(self.points):
            raise InputError(f"SampleSet has {len(self.points)} clouds but {len(self.fields)} object fields")

    def __len__(self) -> int:
        return len(self.object_index)

    def subset(self, index: torch.Tensor) -> "SampleSet":
        """The samples at `index`, with only the clouds they use."""
        used, remapped = torch.unique(self.object_index[index], return_inverse=True)
        return SampleSet(self.points[used], remapped, self.grasps[index], self.fields_of(used))

    def fields_of(self, clouds: torch.Tensor):
        """The fields of the clouds at `clouds` (None when the set has none)."""
        return None if self.fields is None else self.fields.select(clouds)

    def batches(self, batch_size: int, generator: torch.Generator | None = None, shuffle: bool = True):
        order = torch.randperm(len(self), generator=generator) if shuffle else torch.arange(len(self))
        for start in range(0, len(self), batch_size):
            yield self.subset(order[start:start + batch_size])

    @staticmethod
    def concat(sets: list["SampleSet"]) -> "SampleSet":
        offsets, total = [], 0
        for s in sets:
            offsets.append(total)
            total += len(s.points)
        fields = None
        if sets and all(s.fields is not None for s in sets):
            from nicag.energy.object_field import FieldStack

            fields = FieldStack.cat([s.fields for s in sets])
        return SampleSet(
            torch.cat([s.points for s in sets]),
            torch.cat([s.object_index + o for s, o in zip(sets, offsets)]),
            Grasp.cat([s.grasps for s in sets]),
            fields,
        )
