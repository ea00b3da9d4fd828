# The README's main job: a wave domain D_{A,ω} (Eq. 25, built in: no data files), its radial ball
# map (Eq. 24), and the minimization of ΣK + λC (Eq. 28) over interior vertices, inversion-free.
name: default
experiment: optimize
description: optimization study on an embedded wave domain (A=0.1, ω=10)
domain:
  kind: wave
  amplitude: [0.1]
  frequency: [10]
  resolution: 4
  edge_length: 0.08
map:
  kind: ball
  a: 1.0
  center: origin
  radius: 1.0
optimize:
  energy: K+lambda*C_smooth
  lam: 1.0
  solver: newton        # projected Newton (lbfgs: optimistix's L-BFGS)
  max_steps: 300
  level: both          # Eq. 28 on Eq. 15 vertex Jacobians + the same energy per tet (a barrier against flat tets)
  split_boundary_tets: true    # interior-edge midpoints in the all-boundary tets: else they, and the vertices they pin, cannot change
  boundary: fixed       # bitwise as the ball map put it (sphere: unfold and slide on the sphere)
