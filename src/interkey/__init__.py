"""interkey: global localization of a LiDAR vehicle on OpenStreetMap by cross-modal intersection
keypoints (InterKey, Tran et al.).

The package is organised one module per stage; see ``docs/architecture.md``. The most used entry
points are re-exported lazily by the stage packages themselves (``interkey.osm``,
``interkey.describe``, ``interkey.database``, ``interkey.pipeline``)."""

__version__ = "0.1.0"
