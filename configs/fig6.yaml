# Paper Fig. 6: shape similarity in the (K̄, C̄) plane — Sumner cat and lion poses.
name: fig6
experiment: fig6
map:
  kind: ball
  center: centroid
optimize:
  max_steps: 100
  boundary: sphere
  split_boundary_tets: true
params:
  edge_length: 0.08
  optimize: true
