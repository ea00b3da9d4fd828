# Paper Fig. 6: shape similarity in the (K̄, C̄) plane — Sumner cat and lion poses.
# Each surface is repaired and meshed keeping its genus-0 topology, to 8,000 tets (±5%;
# TetGen keeps every surface triangle, so the repaired surface is simplified to reach the count), scaled to its
# unit bounding sphere (k = 1), then (a) ball-mapped radially about its centroid (the paper's map) and
# (b) parametrized injectively (sphere map of the boundary, harmonic interior, ΣK + λC).
name: fig6
experiment: fig6
map:
  kind: ball
  center: centroid
optimize:
  solver: newton  # parametrize's default: the sphere map's boundary held, then sliding
  newton_hessian: tet  # parametrize's default: the per-tet (1-ring) proxy Hessian
  max_steps: 100
  boundary: sphere
  split_boundary_tets: true
params:
  edge_length: 0.04
  target_tets: 8000
  mesher: tetgen  # every pose alike: TetGen keeps the repaired surface, simplified (quadric) to reach target_tets
  optimize: true
