# Waymo Open Dataset 3D semantic segmentation types (Segmentation.Type) -> SemanticKITTI raw ids.
# Source: waymo-open-dataset, src/waymo_open_dataset/protos/segmentation.proto
#   https://github.com/waymo-research/waymo-open-dataset/blob/master/src/waymo_open_dataset/protos/segmentation.proto
# Curbs (17) fold into sidewalk, walkable (21: grassy hills, walkways) into other-ground.
name: waymo
source: https://github.com/waymo-research/waymo-open-dataset/blob/master/src/waymo_open_dataset/protos/segmentation.proto
map:
  0: 0     # TYPE_UNDEFINED
  1: 10    # TYPE_CAR
  2: 18    # TYPE_TRUCK
  3: 13    # TYPE_BUS
  4: 20    # TYPE_OTHER_VEHICLE
  5: 32    # TYPE_MOTORCYCLIST
  6: 31    # TYPE_BICYCLIST
  7: 30    # TYPE_PEDESTRIAN
  8: 81    # TYPE_SIGN
  9: 99    # TYPE_TRAFFIC_LIGHT
  10: 80   # TYPE_POLE
  11: 99   # TYPE_CONSTRUCTION_CONE
  12: 11   # TYPE_BICYCLE
  13: 15   # TYPE_MOTORCYCLE
  14: 50   # TYPE_BUILDING
  15: 70   # TYPE_VEGETATION
  16: 71   # TYPE_TREE_TRUNK
  17: 48   # TYPE_CURB
  18: 40   # TYPE_ROAD
  19: 40   # TYPE_LANE_MARKER
  20: 49   # TYPE_OTHER_GROUND
  21: 49   # TYPE_WALKABLE
  22: 48   # TYPE_SIDEWALK
