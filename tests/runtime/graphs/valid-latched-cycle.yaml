# A loop closed by a latched edge is allowed.
name: loop
nodes:
  - id: a
    operator: atlas_flow.examples:Scale
    inputs: {x: {source: b/y, latched: true}}
  - id: b
    operator: atlas_flow.examples:Scale
    inputs: {x: a/y}
