"""Simulation layer (Newton): the SMPL humanoid asset and its Newton worlds.

- :mod:`morph_warp.sim.humanoid_asset` — the MJCF asset: generation from the skeleton and shape
  tables, joint limits and hinge orders, reading the file back (numpy, no Newton).
- :mod:`morph_warp.sim.pd_gains` — per-joint PD gain tables (Morph's code, PHC).
- :mod:`morph_warp.motion.joint_coords` — local joint rotations <-> Newton ``joint_q`` (numpy, no Newton).
- :mod:`morph_warp.sim.humanoid` — adds the humanoid to a ``newton.ModelBuilder`` in SMPL body
  order with PD drives, and builds replicated worlds with a ground plane and SolverMuJoCo.

All Newton calls of the project live in this package; submodules are imported explicitly so that
the numpy-only ones do not pull in Newton.
"""
