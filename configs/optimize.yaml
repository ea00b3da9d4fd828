# Optimization study with a λ sweep: wave domain → ball map → ΣK + λC (Eq. 28).
# The boundary stays bitwise where the ball map put it; the all-boundary tets get interior vertices
# (split_boundary_tets), without which they and the vertices they pin could not change.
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
  solver: newton
  max_steps: 300
  boundary: fixed
  split_boundary_tets: true
sweep:
  optimize.lam: [0.25, 1.0, 4.0]
