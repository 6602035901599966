# nuScenes-lidarseg category indices (the 32 classes of the lidarseg .bin files, uint8 per point)
# -> SemanticKITTI raw ids.
# Source: nuScenes devkit, lidarseg category indices (category.json of v1.0 lidarseg; the same
# index table is in the devkit's docs/instructions_lidarseg.md).
#   https://github.com/nutonomy/nuscenes-devkit/blob/master/docs/instructions_lidarseg.md
# flat.driveable_surface is every drivable surface (road and parking): it becomes road.
name: nuscenes-lidarseg
source: https://github.com/nutonomy/nuscenes-devkit/blob/master/docs/instructions_lidarseg.md
map:
  0: 0     # noise
  1: 99    # animal
  2: 30    # human.pedestrian.adult
  3: 30    # human.pedestrian.child
  4: 30    # human.pedestrian.construction_worker
  5: 30    # human.pedestrian.personal_mobility
  6: 30    # human.pedestrian.police_officer
  7: 30    # human.pedestrian.stroller
  8: 30    # human.pedestrian.wheelchair
  9: 51    # movable_object.barrier
  10: 99   # movable_object.debris
  11: 99   # movable_object.pushable_pullable
  12: 99   # movable_object.trafficcone
  13: 99   # static_object.bicycle_rack
  14: 11   # vehicle.bicycle
  15: 13   # vehicle.bus.bendy
  16: 13   # vehicle.bus.rigid
  17: 10   # vehicle.car
  18: 20   # vehicle.construction
  19: 20   # vehicle.emergency.ambulance
  20: 20   # vehicle.emergency.police
  21: 15   # vehicle.motorcycle
  22: 20   # vehicle.trailer
  23: 18   # vehicle.truck
  24: 40   # flat.driveable_surface
  25: 49   # flat.other
  26: 48   # flat.sidewalk
  27: 72   # flat.terrain
  28: 50   # static.manmade (buildings, walls, poles, signs: mostly buildings in the BEV)
  29: 99   # static.other
  30: 70   # static.vegetation
  31: 0    # vehicle.ego
