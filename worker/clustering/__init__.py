"""Batch clustering of a map's segments (issue 5): pure algorithms over arrays, no I/O.

- ``stable_ids``: map a new clustering onto the ids operators already use.
- ``graph``: components of the stored association edges under thresholds (Mason 2014).
- ``sweep``: the paper's parameter sweep over cached pair scores (Mason 2014 Sec. VII).
- ``dp``: the Dirichlet-process mixture of multinomials over visual words (Mason 2012).
- ``words``: the visual vocabulary (K-means over ORB descriptors, Mason 2012 Sec. VII).
- ``kmeans_tv``: the K-means baseline of Mason 2012 Table II.
- ``metrics``: the papers' pair-counting scores.
"""
