# Paper Fig. 6: shape similarity in the (K̄, C̄) plane — Sumner cat and lion poses.
# These settings are the ones behind the README's fig6 figures (about 25 min on 2 cores).
name: fig6
experiment: fig6
map:
  kind: ball
  center: centroid
optimize:
  max_steps: 30
  untangle_steps: 3
  boundary: fixed
  split_boundary_tets: true
params:
  edge_length: 0.08
  optimize: true
