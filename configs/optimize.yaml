# Optimization study with a λ sweep: wave domain → ball map → ΣK + λC (Eq. 28).
# The boundary slides on the sphere: with it fixed, the one all-boundary tet that the ball map of
# this mesh inverts cannot be fixed (set optimize.boundary=fixed to see the honest failure report).
name: optimize
experiment: optimize
domain:
  kind: wave
  amplitude: [0.1]
  frequency: [10]
  resolution: 4
  edge_length: 0.08
map:
  kind: ball
optimize:
  energy: K+lambda*C_smooth
  solver: lbfgs
  max_steps: 300
  boundary: sphere
  split_boundary_tets: false   # true adds a centroid vertex per all-boundary sliver; its Eq. 15 ring is that flat sliver, so its K is huge and cannot drop
sweep:
  optimize.lam: [0.25, 1.0, 4.0]
