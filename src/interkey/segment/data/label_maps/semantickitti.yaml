# SemanticKITTI raw label ids: already the ids interkey uses (identity; the instance id is kept).
# Source: semantic-kitti-api, config/semantic-kitti.yaml, "labels"
#   https://github.com/PRBonn/semantic-kitti-api/blob/master/config/semantic-kitti.yaml
name: semantickitti
source: https://github.com/PRBonn/semantic-kitti-api/blob/master/config/semantic-kitti.yaml
identity: true
