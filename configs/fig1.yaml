# Paper Fig. 1: cube → ball and cube → cylinder (Eq. 22), distributions of K, C, σ; refinement in N.
name: fig1
experiment: fig1
params:
  n: [4, 8, 16]
  maps: [cube-ball, cube-cylinder]
  split: 6
