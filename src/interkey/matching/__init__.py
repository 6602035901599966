"""Matching a query's keypoints against the database (Sec. III-D2) and what this project adds.

* :mod:`~interkey.matching.match` -- the matcher: every variant of a query (branch orientations,
  the orientation refinement's turns, the offset search's building shifts) against the database,
  the top-N candidates and the paper's decision;
* :mod:`~interkey.matching.verify` -- the geometric verification of the candidates against the
  map's centrelines and building outlines (beyond the paper);
* :mod:`~interkey.matching.landmark_memory` -- the candidates of the last windows at the same
  intersection re-judged together (beyond the paper).

The descriptor methods they match with are registered in :mod:`interkey.methods`; the search
layout they scan lives with the database (:mod:`interkey.database.search`).
"""

from .match import Candidate, Matcher, SiteMatch

__all__ = ["Candidate", "Matcher", "SiteMatch"]
