# Paper Fig. 5: K̄, C̄ of the ball map of D_{A,ω} vs A (ω = 10) and vs ω (A = 0.1), with fits.
name: fig5
experiment: fig5
domain:
  kind: wave
  resolution: 5
  edge_length: 0.04
map:
  kind: ball
params:
  amplitudes: [0.025, 0.05, 0.075, 0.1, 0.15, 0.2]
  fixed_frequency: 10
  frequencies: [2, 4, 6, 8, 10, 12, 14]
  fixed_amplitude: 0.1
