# Map real RGB-D frames: the ICL-NUIM living-room frames (../shared/data) through the mapper,
# saved as a map directory when the frames are done.
#   atlas-flow run graphs/dataset_icl.yaml
#   atlas-flow map info runs/icl-map
name: dataset-icl
network: {mode: peer, listen: [tcp/127.0.0.1:7452]}
nodes:
  - id: camera
    operator: operators.sources.dataset_operator:DatasetSource
    params: {path: ../shared/data/icl-livingroom-5, stop_at_end: true}
    inputs: {tick: timer/ms/2500}
    ends_graph: true
  - id: mapper
    operator: operators.mapper.operator:Mapper
    params: {width: 160, height: 120, features: none, submap_radius: 3.0,
             save_map_on_exit: runs/icl-map}
    inputs:
      rgbd: {source: camera/rgbd, queue: {policy: fifo, size: 8}}
      tick: timer/hz/1
  - id: viewer
    operator: operators.viewer.operator:Viewer
    inputs: {rgbd: camera/rgbd, local_map: mapper/local_map}
