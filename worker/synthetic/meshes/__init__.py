"""Bodies we did not design: third-party meshes, posed and rendered, with API.md joint truth.

- :mod:`.makehuman`: the MakeHuman CC0 base mesh, skinned (163 bones) and posed by DeepMimic
  clips (:mod:`.deepmimic`: clip reader, interpolation, forward kinematics);
- :mod:`.cesiumman`: Khronos' CesiumMan (CC-BY 4.0) with its own walk (:mod:`.gltf`: a
  minimal glTF 2.0 reader);
- :mod:`.vlasic`: real performers' meshes (MIT AMA, Vlasic et al. 2008), no skeleton:
  plausibility checks only;
- :mod:`.mesh_render`: exact pixel-centre silhouettes of triangle meshes;  :mod:`.geom`:
  quaternions, OBJ reader, point-in-mesh, limb cross-sections, anthropometry tables;
- :mod:`.capture`: :func:`mesh_capture`, whole captures like ``synthetic.make_capture``.

The data is read from ``../shared/data`` beside the repository
(``hullskel.worker.synthetic._common.SHARED_DATA``) and never copied into it;
:func:`data_available` says whether it is there.  How each API.md joint is taken from each
rig is in ``docs/mesh_bodies.md``.
"""

from hullskel.worker.synthetic.meshes.capture import (  # noqa: F401 - the package's API
    FAMILIES,
    MAKEHUMAN_STATURE,
    MeshCapture,
    cesiumman,
    data_available,
    makehuman,
    mesh_capture,
    pose_mesh,
)
