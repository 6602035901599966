# SemanticPOSS label ids -> SemanticKITTI raw ids.
# Source: the SemanticPOSS dataset's label table (semantic-poss.yaml of its development kit;
# dataset page http://www.poss.pku.edu.cn/semanticposs.html). Ids 1-3 and 18-20 are unused.
# SemanticPOSS has one class "ground" for every ground surface: it becomes road, so a run on
# SemanticPOSS labels sees sidewalks and squares as road.
name: semanticposs
source: http://www.poss.pku.edu.cn/semanticposs.html (semantic-poss.yaml)
map:
  0: 0     # unlabeled
  1: 0     # unused
  2: 0     # unused
  3: 0     # unused
  4: 30    # 1 person
  5: 30    # 2+ person
  6: 31    # rider
  7: 10    # car
  8: 71    # trunk
  9: 70    # plants
  10: 81   # traffic sign 1 (standing)
  11: 81   # traffic sign 2 (hanging)
  12: 81   # traffic sign 3 (high/big hanging)
  13: 80   # pole
  14: 99   # trashcan
  15: 50   # building
  16: 99   # cone/stone
  17: 51   # fence
  18: 0    # unused
  19: 0    # unused
  20: 0    # unused
  21: 11   # bike
  22: 40   # ground
