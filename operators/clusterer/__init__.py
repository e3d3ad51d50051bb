"""Metric-semantic clustering of submaps into region trees, task relevance of trees and of the
local map (paper: "Metric-semantic clustering"). Core: ``tree`` (clustering), ``scoring``
(relevance up the trees), ``grid`` (local-map relevance); ``operator.Clusterer`` is the shell."""
