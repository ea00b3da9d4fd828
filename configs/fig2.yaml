# Paper Fig. 2: effect of a on the ball map of a real model (qc_tool's bunny tet mesh), yz sections.
name: fig2
experiment: fig2
domain:
  kind: tets
  path: data:tets/qc_tool/bunny_attributes.t
map:
  kind: ball
  center: bbox
  radius: 1.0
params:
  a: [0.5, 1.0, 2.0]
  section_axis: x
