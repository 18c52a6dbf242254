defaults:
  - _speed_limit
  - _self_

name: SpeedLimit2D-v0
