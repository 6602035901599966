"""The map side's database (Sec. III-D1): every map intersection described once, in one file.

* :mod:`~interkey.database.ikdb` -- the ``.ikdb`` file: :class:`Database`, its build from a map
  in one process (:func:`build_database`) and its loading (:func:`load_database`);
* :mod:`~interkey.database.search` -- the search layout stored in it (the bit-sliced blocks of
  the descriptors and the spatial grid of their positions) and the scans over it;
* :mod:`~interkey.database.tiles` and :mod:`~interkey.database.build` -- the tiled build of a
  large map on several processes, byte for byte the database of the one-process build.
"""

from .ikdb import Database, build_database, load_database

__all__ = ["Database", "build_database", "load_database"]
