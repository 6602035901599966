"""Labels from raw scans: per-point features (:mod:`.features`), the shipped boosted-trees model
evaluated by numba (:mod:`.model`, trained by :mod:`.train`), label maps of other networks
(:mod:`.label_maps`) and the relabelled sequence of ``--labels auto`` / ``--label-map``
(:mod:`.sequence`)."""
