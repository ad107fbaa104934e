"""One grasp energy for synthesis, refinement and the grasp model's training terms.

Below the data layer: it knows hands and meshes, not datasets or models.

- `hand_spheres`: a hand as contact pads and a sphere cover of its links (from its URDF);
- `hand_body.HandBody`: the same as torch tensors, posed in one batched step;
- `object_field`: an object's signed distance field (`ObjectField`), and fields of several
  objects queried together (`FieldStack`);
- `terms`: the energy's terms as pure batched functions;
- `grasp_energy.GraspEnergy`: the synthesizer's energy of hand poses on one object.
"""
