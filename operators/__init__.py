"""The ATLAS operators, one folder each; they share only messages (``operators.msgs``) and
the small common modules under ``operators.common`` (camera model, geometry, relevance, images,
data paths). Evaluation code reads ground truth through ``operators.sim.groundtruth`` only,
and data-set code renders labelled frames through ``operators.sim.offline`` only (the sim's
two declared interfaces); ``operators.testing`` holds test worlds and synthetic data, never
used by an operator."""
