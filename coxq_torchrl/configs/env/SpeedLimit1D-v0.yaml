defaults:
  - _speed_limit
  - _self_

name: SpeedLimit1D-v0
