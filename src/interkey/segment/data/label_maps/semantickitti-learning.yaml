# SemanticKITTI learning ids 0-19 (what RangeNet++, SalsaNext, Cylinder3D and most networks trained on
# SemanticKITTI write) -> raw ids: the "learning_map_inv" of semantic-kitti-api's config.
# Source: https://github.com/PRBonn/semantic-kitti-api/blob/master/config/semantic-kitti.yaml
name: semantickitti-learning
source: https://github.com/PRBonn/semantic-kitti-api/blob/master/config/semantic-kitti.yaml (learning_map_inv)
map:
  0: 0     # unlabeled
  1: 10    # car
  2: 11    # bicycle
  3: 15    # motorcycle
  4: 18    # truck
  5: 20    # other-vehicle
  6: 30    # person
  7: 31    # bicyclist
  8: 32    # motorcyclist
  9: 40    # road
  10: 44   # parking
  11: 48   # sidewalk
  12: 49   # other-ground
  13: 50   # building
  14: 51   # fence
  15: 70   # vegetation
  16: 71   # trunk
  17: 72   # terrain
  18: 80   # pole
  19: 81   # traffic-sign
