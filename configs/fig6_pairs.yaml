# Paper Fig. 6 by direct maps (issue 32 item 4): the 8 Sumner poses (cat-reference, cat-01..03,
# lion-reference, lion-01..03), each meshed as fig6 meshes it (TetGen, 8,000 tets ±5%, scaled to its unit
# bounding sphere), parametrized once onto the ball (cached), then an injective map between every pair:
# 28 pairs through `voldist compare`'s many-shapes mode. max K and C̄ of each map are upper estimates of
# K(A, B), C(A, B) (Eq. 18–19); the report gives the inter/intra ratio and the leave-one-out 1-NN of the
# animal label for these distances, beside the via-ball descriptors of the same ball maps.
# Resumable: the work folder <out>/fig6_pairs/compare/<point key>/ keeps meshes, ball maps and pair reports.
name: fig6_pairs
experiment: fig6_pairs
optimize:  # parametrize's defaults (PARAMETRIZE_OPTIMIZE), for the ball maps and the maps between
  solver: newton
  newton_hessian: tet
  max_steps: 100
  untangle_steps: 40
  boundary: sphere
  split_boundary_tets: true
params:
  edge_length: 0.04
  target_tets: 8000
  mesher: tetgen
  between:
    target: mean  # max: then p-norm stages of K (issue 32 item 6)
