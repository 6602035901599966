"""Pictures, all in one place: PNG figures for people, never inputs to a computation.

* :mod:`.results`    -- the paper's Fig. 4 and Fig. 5 from evaluations (``interkey evaluate``,
  ``benchmark``, ``demo``);
* :mod:`.descriptor` -- how InterKey describes one site, like the paper's Fig. 2 (``interkey describe``);
* :mod:`.imprint`    -- a site's imprints (``interkey imprints``);
* :mod:`.scan`       -- a top view of one LiDAR scan coloured by label;
* :mod:`.html_report` -- the report folder's self-contained page ``index.html``: interactive maps
  of every sequence's trajectory and matches, the tables, the figures above.

The package imports only the pure modules whose data it draws (:mod:`interkey.types`,
:mod:`interkey.describe`, :mod:`interkey.evaluation`'s metrics and evaluations,
:mod:`interkey.osm.graph`), and nothing below the command line imports it, so a picture can never
pull a stage into a cycle. Importing the package itself loads no submodule (and no matplotlib).
"""
