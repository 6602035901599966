"""interkey: global localization of a LiDAR vehicle on OpenStreetMap by cross-modal intersection
keypoints (InterKey, Tran et al.).

The Python API is on the package itself (``docs/api.md``)::

    import interkey
    cfg = interkey.Config()
    db = interkey.build_database(interkey.read_map("town.osm"), cfg)
    seq = interkey.read_sequence("sequence/")          # a KITTI-layout folder
    result = interkey.localize(seq, db, cfg)
    print(result.poses[-1])                            # x, y (metres, frame G), yaw (rad)

Its names are those of :mod:`interkey.api`, loaded on first use (PEP 562): ``import interkey``
reads this file only, so the command line (which imports the package for ``__version__``)
starts without loading numpy or a stage. The package is organised one module per stage; see
``docs/architecture.md``.

This module stays on the lowest layer, which every module may import: it imports
:mod:`interkey.api`, the top layer, only inside the functions below and for type checkers, never
when it is imported itself (``tests/test_architecture.py`` allows that one arrow up, and checks
that it stays lazy).
"""

__version__ = "0.1.0"

# typing.TYPE_CHECKING without importing typing (tens of milliseconds); type checkers know the name.
TYPE_CHECKING = False
if TYPE_CHECKING:
    from .api import (
        Config,
        Database,
        MapData,
        RunResult,
        ScanSequence,
        build_database,
        load_database,
        localize,
        read_map,
        read_sequence,
    )

__all__ = [
    "Config",
    "Database",
    "MapData",
    "RunResult",
    "ScanSequence",
    "__version__",
    "build_database",
    "load_database",
    "localize",
    "read_map",
    "read_sequence",
]

_LAZY = frozenset(__all__) - {"__version__"}


def __getattr__(name: str) -> object:
    """The API's names on first use (PEP 562)."""
    if name in _LAZY:
        from . import api

        return getattr(api, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})
