"""Odometry: pose files matched to a sequence's frames (:mod:`.files`) and odometry computed from
the scans themselves by KISS-ICP (:mod:`.kiss`, the optional extra ``interkey[odometry]``)."""
